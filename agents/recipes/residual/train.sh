#!/usr/bin/env bash
# The recipe of the shipped residual model (agents/models/residual.zip): a shared 64-64 PPO
# policy whose output, times alpha = 0.3, corrects each robot's own adaptive controller
# (agents.residual), with the leak-free memory, the centralised critic and the internal-force
# reward term (weight 2), on random-full (N 2-16, rolling resistance in a fifth) with the
# narrow reward kernel for 1M timesteps. Usage:
#   agents/recipes/residual/train.sh SEED [NTHREAD] [WEIGHT]  -> runs/residual_seed<SEED>[_w<WEIGHT>]/model.zip
# WEIGHT overrides the internal-force weight (docs/training.md compares 0, 0.5 and 2).
# Seeds 0, 100 and 200 are the three of docs/training.md. Selection rule: each seed's final
# model; the shipped seed is the one with the highest success on random-full 1000-1019
# (transport compare --episodes 20 --seed 1000; disjoint from the report's seeds 0-29), ties
# broken by the lower median speed error there. It picked seed 100 (trained as
# `train.sh 100 1 2`, the same config as the default weight).
set -euo pipefail
seed=${1:?usage: train.sh SEED [NTHREAD] [WEIGHT]}
nthread=${2:-null}
weight=${3:-}
out=runs/residual_seed$seed${weight:+_w$weight}
mkdir -p "$out"
python - agents/recipes/residual/residual.json "$nthread" "$weight" > "$out/residual.json" <<'PY'
import json, sys
cfg = json.load(open(sys.argv[1]))
cfg["nthread"] = None if sys.argv[2] == "null" else int(sys.argv[2])
if sys.argv[3]:
    cfg["internal_force_weight"] = float(sys.argv[3])
print(json.dumps(cfg, indent=1))
PY
transport train --config "$out/residual.json" --seed "$seed" --out "$out"
python -m agents.curves "$out" "$out/training.png"
