defaults:
  - schema
  - _self_

hidden: 256          # LSTM hidden size (Table 4)
mlp: 512             # head: Linear(hidden, mlp) -> Tanh -> Linear(mlp, 1)
encoder: identity   # identity (standardised observation) or random_projection (fixed, seeded)
proj_dim: 64         # random_projection output size
