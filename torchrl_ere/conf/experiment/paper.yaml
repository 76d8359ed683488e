# @package _global_
# Gleave et al. 2020's scale: 20M frames, 16,384 frames per batch. Layout from this machine's cores:
# one collector process per core (collector: multi_sync, workers: null), 16 games each on one physics
# thread, each process with its own victim and copy of the policy; the training process runs the
# memory and PPO updates on 2 torch threads. On 2 cores: 2 x 16 games, 512 frames per game and batch;
# on 16 cores: 16 x 16 games, 64 frames per game and batch.
experiment:
  total_frames: 20000000
  frames_per_batch: 16384
  collector: multi_sync
  workers: null
  games_per_worker: 16
  threads_per_worker: 1
  checkpoint_every: 50
  threads: 2
