#!/usr/bin/env bash
# The grasp-force variant: the shipped model fine-tuned for 3M timesteps with the reward's
# grasp_force term (weight 1: the team's peak horizontal grasp force over the even weight
# share). The term reads constraint forces, which the vector env cannot, so this runs on
# the process adapter (--vec-env process). -> runs/ppo_grasp_force/model.zip
set -euo pipefail
transport train --config agents/recipes/ppo/grasp_force.json
python -m agents.curves runs/ppo_grasp_force runs/ppo_grasp_force/training.png
