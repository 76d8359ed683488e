# torchrl_ere.defense.config.ModeConfig: every episode against the fixed adversary (Gleave et al.'s "single")
name: single
