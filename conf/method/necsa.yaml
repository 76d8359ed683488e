# @package _global_
# NECSA (Li et al. 2023): tabular memory, unconditional revision, PPO objective
defaults:
  - override /revision: necsa
  - override /objective: ppo
