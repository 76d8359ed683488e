# @package _global_
# Gleave et al. 2020's scale: 20M frames, 16,384 frames per batch, from 128 games in all: 128 consecutive
# steps of each game per batch, whatever the cores. Layout from the cores this process may use: one worker
# process per 2 cores (workers: null) with 128 / workers games each on 2 physics threads, 2 torch threads
# for the memory and PPO updates. On 2 cores: 1 worker x 128 games; on 16 cores: 8 workers x 16 games.
experiment:
  total_frames: 20000000
  frames_per_batch: 16384
  workers: null
  total_games: 128
  threads_per_worker: 2
  checkpoint_every: 50
  threads: 2
