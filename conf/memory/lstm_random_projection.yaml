# the Table 4 LSTM on a fixed seeded random projection of the observation (NECSA-style)
defaults:
  - lstm
  - _self_
encoder: random_projection
