#!/usr/bin/env bash
# The recipe of the shipped residual model (agents/models/residual.zip): a shared 64-64 PPO
# policy whose output, times alpha = 0.3, corrects each robot's own adaptive controller
# (agents.residual), with the leak-free memory, the centralised critic and the internal-force
# reward term (weight 0.5), on random-full (N 2-16, rolling resistance in a fifth) with the
# narrow reward kernel for 1M timesteps. Usage:
#   agents/recipes/residual/train.sh SEED [NTHREAD] [WEIGHT]  -> runs/residual_seed<SEED>/model.zip
# WEIGHT overrides the internal-force weight (docs/training.md compares 0 and 0.5).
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
