# ablation: patterns of one state (k = 1)
name: ere_state
k: 1
