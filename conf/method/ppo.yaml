# @package _global_
# Gleave et al. 2020: PPO against the fixed victim, no reward revision
defaults:
  - override /revision: none
  - override /objective: ppo
