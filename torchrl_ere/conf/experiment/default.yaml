# @package _global_
# The main job's scale: torchrl_ere.training.config.ExperimentConfig's defaults (409,600 frames = 100
# batches of 4,096 from 32 games on 2 physics threads, about ten minutes on a 2-core CPU).
experiment: {}
