#!/usr/bin/env bash
# The recipe of agents/models/ppo_r6.zip: a fresh run trained on target speeds drawn from
# 0.1-0.3 m/s (target_speed_range), with a leak-free memory (memory_time_constant_s
# null), the progress weight saturated at half the target speed and the arm-limit
# weight 3.0 from the first step; ppo_r4's two stages of reward kernel (100%, then 25%
# of the target speed). The shipped model is the final one, at 20M timesteps. About
# 33 min (one run, shared machine). Run from the repository root with the train extra installed.
set -euo pipefail
here=agents/recipes/ppo_r6
transport train --config $here/stage1.json
transport train --config $here/stage2.json --resume runs/ppo_r6/model.zip
cp runs/ppo_r6/model.zip runs/ppo_r6/ppo_r6.zip
python -m agents.curves runs/ppo_r6 runs/ppo_r6/training.png
