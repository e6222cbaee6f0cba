#!/usr/bin/env bash
# The recipe of agents/models/ppo_r4.zip: a fresh run with memory from the first step and
# the arm-limit penalty at 3.0 (6x the env's 0.5) throughout, in two stages of narrowing
# reward kernel (width 100%, then 25% of the target speed). A policy that learned to lean
# its arms on their joint stops (ppo_r3) keeps bouncing on them; one priced off them from
# the start never learns to. The shipped model is stage 2's 20M checkpoint (written
# during that stage's rollout, before its update): stage 2 at lr 3e-4 fell apart by 25M
# (docs/training.md). About 35 min. Run from the repository root with
# the train extra installed.
set -euo pipefail
here=agents/recipes/ppo_r4
transport train --config $here/stage1.json
transport train --config $here/stage2.json --resume runs/ppo_r4/model.zip
cp runs/ppo_r4/checkpoints/ppo_20010496_steps.zip runs/ppo_r4/ppo_r4.zip
python -m agents.curves runs/ppo_r4 runs/ppo_r4/training.png
