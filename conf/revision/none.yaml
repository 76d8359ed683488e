# no reward revision: with objective=ppo this is Gleave et al. 2020's PPO baseline
name: none
mode: none
