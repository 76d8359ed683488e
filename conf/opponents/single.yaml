# torchrl_ere.defense.config.OpponentsConfig: every episode against the fixed adversary (Gleave et al.'s "single")
name: single
