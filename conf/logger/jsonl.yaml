# torchrl_ere.training.config.LoggerConfig: metrics.jsonl in the run folder only, no torchrl logger (the default;
# logger=csv, tensorboard or wandb add one)
backend: jsonl
