# Victim retraining (python -m torchrl_ere.retrain adversary=<checkpoint> [mode=dual]): the zoo victim the
# adversary attacked, from its published weights, trained with PPO (recurrent for LSTM victims) against
# the fixed adversary. Groups: mode (single, dual), objective, ppo, logger, experiment (the training
# run's own); torchrl_ere.defense.config.RetrainConfig holds the defaults.
defaults:
  - retrain_schema
  - mode: single
  - objective: ppo
  - ppo: default
  - logger: csv
  - _self_
  - experiment: default

seed: 0
device: cpu

hydra:
  run:
    dir: outputs/retrain/${mode.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
