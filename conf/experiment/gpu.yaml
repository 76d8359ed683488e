# @package _global_
# One GPU: the games on MJX (env.physics=mjx, pip install "torchrl_ere[mjx]" plus JAX's CUDA build) and
# everything else on the same device (device=cuda): 4,096 games stepped in one compiled call, the
# victim, the adversary's policy, observation normalisation, ERE's memory and revision, GAE and PPO.
# The paper's PPO settings otherwise; the batch this implies: 4,096 games x 32 steps = 131,072 frames
# per batch (8x the paper's 16,384; 4 epochs of 4 minibatches of 32,768), 153 batches for 20M frames.
env:
  physics: mjx
device: cuda
experiment:
  total_frames: 20000000
  frames_per_batch: 131072
  total_games: 4096
  workers: 1
  collector: single
  checkpoint_every: 10
  threads: 1
