# NECSA (Li et al. 2023), the Table 8 baseline: tabular grid-abstraction memory, unconditional revision
# r += (score - mean score) * eps * 10. Defaults in NecsaConfig: NECSA's fixed random projection to 24
# entries, grid 6, range +-6. The memory group is not used.
name: necsa
mode: necsa
eps: 0.2
