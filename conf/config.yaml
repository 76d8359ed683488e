# The main job (no overrides): SumoAnts, ERE adversary against zoo victim 1, 4.5-7.5 minutes on a
# 2-core CPU to itself. Every group is the config class of the component it builds (torchrl_ere.training.config
# composes them into TrainConfig, whose dataclass defaults are the paper's); the option files below hold
# only what differs from those defaults.
defaults:
  - train_schema
  - env: SumoAnts
  - victim: zoo
  - revision: ere
  - memory: lstm
  - objective: ppo
  - ppo: default
  - logger: jsonl
  - _self_
  - experiment: default
  - optional method: null
  - optional sweep: null

seed: 0
device: cpu          # cpu, cuda, cuda:<i> or auto
resume: false        # continue from the checkpoint in resume_from (default: hydra.run.dir)
resume_from: null

hydra:
  run:
    dir: outputs/${env.name}/${method:${revision.name},${revision.mode},${objective.name}}/${victim:${victim.spec},${victim.masked},${victim.deterministic}}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    app_name: torchrl_ere.train
    header: |
      python -m torchrl_ere.train [group=option] [key=value] ... (also the torchrl_ere-train script): train an
      adversary with PPO, with or without ERE. No overrides: the main job (SumoAnts, ERE against zoo victim 1).
      method=ppo|ere|necsa|guo|wu picks a revision and an objective; -m runs a sweep (every job checked first,
      e.g. -m sweep=table8); resume=true hydra.run.dir=<run dir> continues a killed run.
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${help_groups:train}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
