#!/usr/bin/env bash
# The recipe of agents/models/ppo_r3.zip: ppo_r2 warm-started with memory (the new
# inputs' weights start at zero), then a second stage at a smaller step size, resumed
# from the first stage's 7.5M checkpoint. That checkpoint is written during the first
# stage's last rollout, before its update; the shipped run's first stage went on to
# 15M and was resumed from the same checkpoint. About 20 min (one run, shared machine). Run from the
# repository root with the train extra installed.
set -euo pipefail
here=agents/recipes/ppo_r3
transport train --config $here/stage1.json --timesteps 7500000
transport train --config $here/stage2.json --resume runs/ppo_r3m/checkpoints/ppo_7499904_steps.zip
python -m agents.curves runs/ppo_r3m runs/ppo_r3m_b runs/ppo_r3m_b/training.png
