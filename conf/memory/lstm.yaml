# torchrl_ere.ere.config.MemoryConfig: the Table 4 LSTM on the standardised observation
hidden: 256
