# @package _global_
# The main job's scale: torchrl_ere.training.config.ExperimentConfig's defaults (360,448 frames = 88
# batches of 4,096 from 32 games on 2 physics threads, about ten minutes on a 2-core CPU).
experiment: {}
