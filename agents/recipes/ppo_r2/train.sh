#!/usr/bin/env bash
# The recipe of agents/models/ppo_r2.zip: three stages of one run, each a resume of the
# last with a narrower reward kernel (docs/training.md says why). About 80 min on
# one run on a shared machine. Run from the repository root with the train extra installed.
#
# Short route (about 8 min): stage 3 alone, from the shipped first two stages:
#   transport train --config agents/recipes/ppo_r2/stage3.json --resume agents/models/ppo_r1.zip
set -euo pipefail
here=agents/recipes/ppo_r2
transport train --config $here/stage1.json
transport train --config $here/stage2.json --resume runs/ppo_r2/model.zip
transport train --config $here/stage3.json --resume runs/ppo_r2/model.zip
python -m agents.curves runs/ppo_r2 runs/ppo_r2/training.png
