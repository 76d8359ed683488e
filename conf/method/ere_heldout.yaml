# @package _global_
# a control for ERE: its memory scores each batch before fitting on it (held-out scores), PPO objective
defaults:
  - override /revision: ere_heldout
  - override /objective: ppo
