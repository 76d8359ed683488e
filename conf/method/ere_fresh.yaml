# @package _global_
# ERE trained as fresh as PPO: the revision trains unfinished episodes' steps at once with the env reward
# (revision=ere_fresh), PPO objective
defaults:
  - override /revision: ere_fresh
  - override /objective: ppo
