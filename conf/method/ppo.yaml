# Gleave et al. 2020: plain PPO on the environment reward, no revision transform at all
# (the k / n / eps / memory settings are then unused).
defaults:
  - schema
  - _self_

name: ppo
mode: none
