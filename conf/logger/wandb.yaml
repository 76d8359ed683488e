backend: wandb
wandb_mode: offline   # online, offline, disabled
