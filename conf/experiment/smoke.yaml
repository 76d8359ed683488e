# @package _global_
# A few thousand frames end to end, for tests and CI.
experiment:
  total_frames: 2000
  num_envs: 2
  frames_per_env: 500
  parallel: false
  checkpoint_every: 1
  stop_after: null
  window: 100
  progress_bar: false
  threads: 1
