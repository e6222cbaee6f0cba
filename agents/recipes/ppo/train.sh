#!/usr/bin/env bash
# The recipe of the shipped model (agents/models/ppo.zip): one shared 64-64 PPO policy with
# a leak-free velocity-error memory, trained from scratch on random-full (the whole space
# of transport_v2 a user can ask for, N 2-16) on the batched vector env; the reward kernel
# wide (speed_scale 1.0) for 7M timesteps, then narrow (0.25) to 12M. Usage:
#   agents/recipes/ppo/train.sh SEED        -> runs/ppo_seed<SEED>/model.zip
# The shipped model is the best of seeds 0, 1, 2 on the validation seeds (docs/training.md).
set -euo pipefail
seed=${1:?usage: train.sh SEED}
here=agents/recipes/ppo
out=runs/ppo_seed$seed
transport train --config $here/stage1.json --seed "$seed" --out "$out"
transport train --config $here/stage2.json --seed "$seed" --out "$out" --resume "$out/model.zip"
python -m agents.curves "$out" "$out/training.png"
