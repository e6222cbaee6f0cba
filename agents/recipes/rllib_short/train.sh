#!/usr/bin/env bash
# The RLlib engine's short learning run and its SB3 twin on the same budget and TrainConfig
# (docs/scaling.md quotes both), then the 1 -> 2 env-runner scaling runs. Run from the
# repository root in the rllib venv; Ray starts inside a fresh network namespace here.
set -euo pipefail
here=agents/recipes/rllib_short
ns() { unshare -n sh -c "ip link set lo up && $*"; }
ns nice -n 10 python -m transport_env.cli train --engine rllib --config $here/config.json \
    --num-env-runners 2 --envs-per-runner 8
nice -n 10 python -m transport_env.cli train --config $here/sb3.json
for k in 1 2; do
    ns nice -n 10 python -m transport_env.cli train --engine rllib --config $here/scaling.json \
        --out runs/rllib_scaling_k$k --num-env-runners $k --envs-per-runner 8
done
python -m agents.curves runs/rllib_short runs/rllib_short/training.png
