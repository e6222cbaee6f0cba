#!/usr/bin/env bash
# The recipe of the shipped model (agents/models/ppo.zip): one shared 64-64 PPO policy with
# a leak-free velocity-error memory that integrates clipped errors outside its band (no
# latch), a centralised critic (the team's global state, training only), trained from
# scratch on random-full (N 2-16; rolling resistance up to C_rr 0.1 in a fifth of the
# episodes) on the batched vector env: the reward kernel wide (speed_scale 1.0) for 3M
# timesteps, then narrow (0.25) to 5M. Validation on random-full 1000-1009 every 1M.
# Usage:
#   agents/recipes/ppo/train.sh SEED [NTHREAD]   -> runs/ppo_seed<SEED>/model.zip
# Seeds 0, 100, 200, 300, 400 are the five of docs/training.md: spaced by more than the 32
# copies (copy k of seed s runs the stream s + k), so no two seeds share an episode.
# NTHREAD (default: the cores) is mujoco.batch's; give 1 to run two seeds side by side.
# Selection rule: each seed's final model (no checkpoint picking); the shipped seed is the
# one with the highest success on random-full 1000-1019 (transport compare --episodes 20
# --seed 1000; disjoint from the report's seeds 0-29), ties broken by the lower median
# speed error there. It picked seed 100, of the five (docs/training.md).
set -euo pipefail
seed=${1:?usage: train.sh SEED [NTHREAD]}
nthread=${2:-null}
here=agents/recipes/ppo
out=runs/ppo_seed$seed
mkdir -p "$out"
for stage in stage1 stage2; do
  python - "$here/$stage.json" "$nthread" > "$out/$stage.json" <<'PY'
import json, sys
cfg = json.load(open(sys.argv[1]))
cfg["nthread"] = None if sys.argv[2] == "null" else int(sys.argv[2])
print(json.dumps(cfg, indent=1))
PY
done
transport train --config "$out/stage1.json" --seed "$seed" --out "$out"
transport train --config "$out/stage2.json" --seed "$seed" --out "$out" --resume "$out/model.zip"
python -m agents.curves "$out" "$out/training.png"
