# torchrl_ere.training.config.PPOConfig: Gleave et al. 2020's "paper" PPO hyperparameters
lr: 0.0003
