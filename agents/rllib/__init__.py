"""PPO on RLlib's new API stack: ``transport train --engine rllib`` (the rllib extra, in a
venv of its own: ray pins gymnasium 1.2.2)."""
