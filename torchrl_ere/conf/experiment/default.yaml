# @package _global_
# The main job's scale (torchrl_ere.training.config.ExperimentConfig's defaults): about ten minutes on
# a 2-core CPU.
experiment:
  total_frames: 163840
