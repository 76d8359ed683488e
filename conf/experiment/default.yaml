# @package _global_
# The main job's scale: torchrl_ere.training.config.ExperimentConfig's defaults (450,560 frames = 110
# batches of 4,096 from 32 games on 2 physics threads, 128 steps per game per batch, 5-8 minutes on
# a 2-core CPU).
experiment: {}
