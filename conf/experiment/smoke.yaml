# @package _global_
# A few thousand frames end to end, for tests and CI: 2 games in the training process, 1 physics thread.
experiment:
  total_frames: 2000
  frames_per_batch: 1000
  games_per_worker: 2
  threads_per_worker: 1
  checkpoint_every: 1
  progress_bar: false
