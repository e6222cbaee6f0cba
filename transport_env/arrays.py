"""Array namespaces: the task's batch functions run on numpy arrays and on torch tensors alike.

The functions of ``physics`` (``*_of``), ``observation.build_observations`` and ``task``
(``reward_terms``, ``termination_code``) take their namespace from their arguments: numpy,
unchanged, for numpy arrays and Python numbers (the serial and vector envs), torch for
torch tensors (e.g. ``wp.to_torch`` views of the warp backend's arrays, on their device).
torch is imported only when a tensor is passed. Only the calls whose spelling differs
between the two are here.
"""

from __future__ import annotations

import numpy as np


def namespace(*values):
    """torch if one of ``values`` is a torch tensor, else numpy."""
    for value in values:
        if type(value).__module__.startswith("torch"):
            import torch

            return torch
    return np


def _tensor_like(value, like):
    import torch

    return torch.as_tensor(value, dtype=like.dtype, device=like.device)


def clip(x, low, high):
    """``x`` clipped to [low, high] (numbers or arrays that broadcast with it). numpy:
    minimum(maximum()), which costs less than np.clip on the small arrays of a step."""
    if namespace(x) is np:
        return np.minimum(np.maximum(x, low), high)
    return x.clamp(_tensor_like(low, x), _tensor_like(high, x))


def at_least(x, low):
    """max(x, low) elementwise (``low`` a number or an array that broadcasts with ``x``)."""
    if namespace(x) is np:
        return np.maximum(x, low)
    return x.clamp(min=_tensor_like(low, x))


def amax(x, axis: int):
    """The largest entry along ``axis`` (torch's ``max(dim)`` returns indices too)."""
    if namespace(x) is np:
        return x.max(axis=axis)
    return x.amax(axis)
