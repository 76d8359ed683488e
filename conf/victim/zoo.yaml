defaults:
  - schema
  - _self_

spec: zoo:1            # zoo:<version>, zero, random, or a trained adversary checkpoint path
deterministic: false   # true = mean action (Guo et al.); false = sampled (Gleave et al.'s runs)
masked: false          # Gleave et al.'s masked victim (opponent position frozen at the initial pose)
zoo_dir: null          # null = $TORCHRL_ERE_ZOO
