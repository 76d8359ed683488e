# @package _global_
# ERE, the method: two-case revision with the LSTM memory, PPO objective
defaults:
  - override /revision: ere
  - override /objective: ppo
