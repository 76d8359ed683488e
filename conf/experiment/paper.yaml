# @package _global_
# Gleave et al. 2020's scale: 20M frames, 8 envs x 2048 = 16,384 per batch.
experiment:
  total_frames: 20000000
  num_envs: 8
  parallel: true
  checkpoint_every: 50
