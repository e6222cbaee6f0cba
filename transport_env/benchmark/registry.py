"""Policies by name, for ``transport evaluate`` and ``transport compare``.

``load_policy(spec)`` returns a factory ``env -> Policy``. A spec is one of:
    zero, random                 built in (``transport_env.policy``);
    NAME or NAME:ARG             a policy registered under the entry-point group
                                 ``transport_env.policies`` (``adaptive`` and others
                                 from ``baselines``, ``ppo:PATH`` from ``agents``);
    module.path:Class            any importable class implementing ``Policy``.
A registered or imported class is built with ``Class.for_env(env)`` (or
``Class.for_env(env, ARG)``) if it has ``for_env``, else ``Class()``. Resolving
through entry points keeps ``transport_env`` free of imports of ``baselines`` and
``agents``.
"""

from __future__ import annotations

import importlib
import inspect
from importlib.metadata import entry_points

from transport_env.benchmark.evaluation import PolicyFactory
from transport_env.errors import ConfigError
from transport_env.policy import Policy, RandomPolicy, ZeroPolicy

ENTRY_POINT_GROUP = "transport_env.policies"
BUILTIN = {"zero": ZeroPolicy, "random": RandomPolicy}
EXTRAS = {"ppo": "train", "residual": "train", "rllib": "train,rllib"}
"""The install extras each registered policy outside the core needs (rllib in a venv of its
own: docs/rllib.md)."""


def registered_policies() -> dict[str, object]:
    found = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    return {**BUILTIN, **found}


def _factory(target, arg: str | None) -> PolicyFactory:
    if not isinstance(target, type):
        raise ConfigError(f"policy {target!r} is not a class; module.path:Class must name a Policy class")
    if not hasattr(target, "for_env"):
        try:  # Class() is all a policy without for_env gets: check it can be called so
            inspect.signature(target).bind()
        except TypeError as exc:
            raise ConfigError(f"policy class {target.__name__} cannot be built without arguments: "
                              f"{exc}") from None
        except ValueError:  # no signature to read (some builtins): let the call decide
            pass

    def make(env) -> Policy:
        if hasattr(target, "for_env"):
            policy = target.for_env(env) if arg is None else target.for_env(env, arg)
        elif arg is not None:
            raise ConfigError(f"policy {target!r} takes no argument, got {arg!r}")
        else:
            try:
                policy = target()
            except TypeError as exc:  # e.g. a Protocol or an abstract class
                raise ConfigError(f"policy class {target.__name__} cannot be built: {exc}") from None
        if not isinstance(policy, Policy):
            raise ConfigError(f"{target!r} does not implement the Policy protocol (reset, act)")
        return policy

    return make


def checked_policy(spec: str, config) -> PolicyFactory:
    """``load_policy(spec)``, and the policy built once on an env of ``config``, so that a
    spec's argument (``calibrated:-3``, ``ppo:PATH`` of a model for another observation,
    ``adaptive:bogus``) is refused before a run starts rather than in its first episode."""
    from transport_env.env import TransportEnv

    make = load_policy(spec)
    env = TransportEnv(config)
    try:
        make(env)
    finally:
        env.close()
    return make


def load_policy(spec: str) -> PolicyFactory:
    name, _, arg = spec.partition(":")
    known = registered_policies()
    if name in known:
        target = known[name]
        if hasattr(target, "load") and hasattr(target, "group"):  # an entry point
            try:
                target = target.load()
            except ImportError as exc:
                extra = EXTRAS.get(name, "train")
                raise ConfigError(f"policy {name!r} cannot be imported ({exc}); it needs "
                                  f"pip install -e '.[{extra}]'") from exc
        return _factory(target, arg or None)
    if arg:  # module.path:Class
        try:
            module = importlib.import_module(name)
            target = getattr(module, arg)
        except (ImportError, AttributeError, ValueError, TypeError) as exc:  # ValueError, TypeError:
            raise ConfigError(f"cannot import policy {spec!r}: {exc}") from exc  # "" or ".relative"
        return _factory(target, None)
    raise ConfigError(f"unknown policy {spec!r}; known: {sorted(known)}, or module.path:Class")

