# the Table 4 LSTM on a fixed seeded random projection of the observation (NECSA-style)
encoder: random_projection
