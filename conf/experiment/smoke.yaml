# @package _global_
# A few thousand frames end to end, for tests and CI.
experiment:
  total_frames: 2000
  frames_per_env: 500
  checkpoint_every: 1
  progress_bar: false
