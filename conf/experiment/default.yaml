# @package _global_
# The main job's scale: about ten minutes on a 2-core CPU.
experiment:
  total_frames: 163840
  num_envs: 2
  frames_per_env: 2048
  parallel: false      # SerialEnv: on 2 shared cores ParallelEnv measured 3-4x slower here
  checkpoint_every: 10
  stop_after: null
  window: 100
  progress_bar: true
  threads: 1
