"""PPO on stable-baselines3: ``transport train`` (``--engine sb3``, the default)."""
