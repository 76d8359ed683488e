# Victim retraining (python -m torchrl_ere.retrain adversary=<checkpoint> [opponents=dual]): the zoo victim the
# adversary attacked, from its published weights, trained with PPO (recurrent for LSTM victims) against
# the fixed adversary. Groups: opponents (single, dual), objective (ppo), ppo, logger, experiment (the training
# run's own); torchrl_ere.defense.config.RetrainConfig holds the defaults.
defaults:
  - retrain_schema
  - opponents: single
  - objective: ppo
  - ppo: default
  - logger: jsonl
  - _self_
  - experiment: default

seed: 0
device: cpu

hydra:
  run:
    # <game>/<victim> are the adversary checkpoint's game and the zoo victim retrained (e.g. SumoAnts/zoo1)
    dir: outputs/retrain/${retrain_target:${adversary},${victim_version}}/${opponents.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    app_name: torchrl_ere.retrain
    header: |
      python -m torchrl_ere.retrain adversary=<checkpoint or run dir> [group=option] [key=value] ...
      (also the torchrl_ere-retrain script): retrain the zoo victim the adversary attacked, from its published
      weights, with PPO against the fixed adversary (opponents=single) or against it and its zoo opponent (opponents=dual).
      -m runs a sweep (every job checked first); resume=true hydra.run.dir=<run dir> continues a killed run.
      The game, the sides and the victim come from the adversary checkpoint (victim_version=<v> picks another).
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${help_groups:retrain}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
