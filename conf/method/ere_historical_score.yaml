defaults:
  - schema
  - _self_

name: ere_historical_score
mode: historical_score        # two_case (ERE), all_case, historical_score, none (plain PPO: no revision at all)
k: 3              # pattern length in states (1 = the "state" ablation)
n: 100             # group size of the running mean of returns (Eq. 4)
eps: 0.1           # revision strength (Eq. 3)
fit_steps: 4       # memory gradient steps per batch of finished episodes
lr: 0.001          # memory Adam learning rate
