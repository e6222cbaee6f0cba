#!/usr/bin/env bash
# The RLlib engine's short learning run, then the throughput runs on one budget (300k agent
# steps): the SB3 engine (480k slot steps, ~300k agent steps) and RLlib with 1 and 2 env
# runners (docs/scaling.md points here). Run from the
# repository root in the rllib venv; Ray starts inside a fresh network namespace here.
set -euo pipefail
here=scripts/rllib_scaling
ns() { unshare -n sh -c "ip link set lo up && $*"; }
ns nice -n 10 python -m transport_env.cli train --engine rllib --config $here/config.json \
    --num-env-runners 2 --envs-per-runner 8
nice -n 10 python -m transport_env.cli train --config $here/sb3_throughput.json
for k in 1 2; do
    ns nice -n 10 python -m transport_env.cli train --engine rllib --config $here/scaling.json \
        --out runs/rllib_scaling_k$k --num-env-runners $k --envs-per-runner 8
done
python -m agents.curves runs/rllib_short runs/rllib_short/training.png
