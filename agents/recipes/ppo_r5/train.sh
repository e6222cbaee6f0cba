#!/usr/bin/env bash
# The recipe of agents/models/ppo_r5.zip: agents/models/ppo_r4.zip (its own recipe is
# agents/recipes/ppo_r4/train.sh) fine-tuned for 1M timesteps with two changes, both
# aimed at ppo_r4's constant 1.27% speed bias (docs/training.md):
#   * memory_time_constant_s null: the velocity-error integrals no longer leak. A policy
#     at rest with a leaky integral I holds the error I / tau; with a pure one it can
#     rest only where the error is zero.
#   * reward.progress_saturation 0.5: the direction term's progress weight is flat near
#     the target speed, so running fast no longer pays more than running slow.
# The shipped model is the 999,936-step checkpoint. Carried on (attempt_6M_not_kept.json)
# the same run was as good at 2M and ran a steady 10.2% fast from 3M on. A few minutes
# (one run, shared machine). Run from the repository root with the train extra installed.
set -euo pipefail
here=agents/recipes/ppo_r5
transport train --config $here/finetune.json
cp runs/ppo_r5/checkpoints/ppo_999936_steps.zip runs/ppo_r5/ppo_r5.zip
