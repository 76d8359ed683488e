# @package _global_
# a control for ERE: a constant of ERE's size added to won episodes' steps, taken from lost ones', no memory;
# PPO objective
defaults:
  - override /revision: outcome_shaping
  - override /objective: ppo
