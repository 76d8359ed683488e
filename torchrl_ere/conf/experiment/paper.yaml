# @package _global_
# Gleave et al. 2020's scale: 20M frames, 16,384 frames per batch. Layout from the cores this process may use:
# one worker process per 2 cores (workers: null), 16 games each on 2 physics threads, 2 torch threads
# for the memory and PPO updates. On 16 cores: 8 workers x 16 games x 128 frames per game.
experiment:
  total_frames: 20000000
  frames_per_batch: 16384
  workers: null
  games_per_worker: 16
  threads_per_worker: 2
  checkpoint_every: 50
  threads: 2
