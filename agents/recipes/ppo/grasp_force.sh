#!/usr/bin/env bash
# The grasp-force variant: the shipped model fine-tuned for 2M timesteps at lr 5e-5 with the reward's
# grasp_force term (weight 0.3: the team's peak horizontal grasp force over the even weight
# share), on the batched vector env like the other recipes. -> runs/ppo_grasp_force/model.zip
set -euo pipefail
transport train --config agents/recipes/ppo/grasp_force.json
python -m agents.curves runs/ppo_grasp_force runs/ppo_grasp_force/training.png
