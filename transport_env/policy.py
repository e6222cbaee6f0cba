"""The one interface every controller implements, plus the trivial reference points."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """A decentralized team policy: one call maps every agent's observation to its action.

    ``reset(seed)`` starts an episode (clears adaptive state, seeds any randomness);
    ``act(observations)`` takes ``{agent: obs}`` and returns ``{agent: action}``.
    The evaluation harness and the CLI treat every policy alike through this.
    """

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]: ...


class ZeroPolicy:
    """Every motor off: the robots only hold the payload."""

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: np.zeros(3, dtype=np.float32) for a in observations}


class RandomPolicy:
    """Uniform random normalised torques, seeded by ``reset``."""

    def __init__(self, seed: int | None = None):
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self._rng.uniform(-1.0, 1.0, 3).astype(np.float32) for a in observations}
