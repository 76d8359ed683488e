# ERE (the method): revise wins upward, losses downward
defaults:
  - schema
  - _self_

name: ere
mode: two_case          # two_case, all_case, historical_score, none
k: 3                     # pattern length in states
n: 100                   # group size of the running mean of returns (Eq. 4)
eps: 0.1                 # revision strength (Eq. 3)
fit_steps: 8             # memory Adam steps per batch of finished episodes (0 freezes it)
fit_batch_size: 256      # patterns per memory Adam step (null: all)
lr: 0.001                # memory Adam learning rate
pad: null                # null or edge (repeat the final state so every step has a pattern)
