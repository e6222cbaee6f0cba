"""The tqdm bar of timesteps trained, as both engines move it."""

from __future__ import annotations


def advance(bar, trained: int) -> None:
    """Move the tqdm ``bar`` to ``trained`` timesteps (counted as its ``initial`` was).
    Training runs whole batches (an SB3 rollout, an RLlib iteration), so the last may end
    past the total asked for: the total is then raised to the count trained, so that the
    bar shows what was trained and never counts past its total."""
    if trained > bar.total:
        bar.total = trained
    bar.update(trained - bar.n)
