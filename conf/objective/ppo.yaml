# torchrl_ere.training.objectives.ObjectiveConfig: PPO's clipped surrogate (Gleave et al.)
name: ppo
