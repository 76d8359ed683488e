# @package _global_
# Gleave et al. 2020's scale (baselines.md): 20M frames, 8 envs x 2048 = 16,384 per batch.
# The PPO hyperparameters of that setup are ppo/default.yaml's.
experiment:
  total_frames: 20000000
  num_envs: 8
  frames_per_env: 2048
  parallel: true
  checkpoint_every: 50
  stop_after: null
  window: 100
  progress_bar: true
  threads: 1
