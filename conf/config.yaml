# The main job (no overrides): SumoAnts, ERE adversary against zoo victim 1, about ten minutes on a
# 2-core CPU. Every key below is a field of torchrl_ere.training.config.TrainConfig.
defaults:
  - train_schema
  - env: SumoAnts
  - victim: zoo
  - method: ere
  - memory: lstm
  - ppo: default
  - logger: csv
  - _self_
  - experiment: default

seed: 0
device: cpu          # cpu, cuda, cuda:<i> or auto
resume: false        # continue from the checkpoint in resume_from (default: hydra.run.dir)
resume_from: null

hydra:
  run:
    dir: outputs/${env.name}/${method.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
