# @package _global_
# The main job's scale: torchrl_ere.training.config.ExperimentConfig's defaults (450,560 frames = 110
# batches of 4,096 from 32 games on 2 physics threads, 128 steps per game per batch, 5-8 minutes on
# a 2-core CPU). Checkpoints: every checkpoint_every iterations (10), and at the end of the first
# iteration that ends checkpoint_minutes (10) or more after the last one (null: by iterations only), so a
# kill costs at most about that much work whatever the batch; a stop signal (SIGTERM, SIGINT, SIGUSR1,
# SIGUSR2) checkpoints the iteration under way and exits.
experiment: {}
