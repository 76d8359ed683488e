# torchrl_ere.victims.config.VictimConfig: zoo victim 1, sampled (Gleave et al.'s runs)
spec: zoo:1
