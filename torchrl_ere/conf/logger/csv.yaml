# torchrl_ere.training.config.LoggerConfig
backend: csv
