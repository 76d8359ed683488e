# NECSA (Li et al. 2023), the Table 8 baseline: tabular grid-abstraction memory, unconditional revision
# r += (score - mean score) * eps * 10. Defaults in NecsaConfig: grid 6, range +-6, the 24-wide random
# projection for the humanoid games (observations wider than 200 entries). The memory group is not used.
name: necsa
mode: necsa
eps: 0.2
