defaults:
  - schema
  - _self_

backend: wandb
project: torchrl_ere     # W&B project
wandb_mode: offline      # W&B only: online, offline, disabled
