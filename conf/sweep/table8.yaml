# @package _global_
# Table 8: PPO / ERE / NECSA x four games x 5 seeds at the paper's scale, 60 jobs.
#   python -m torchrl_ere.train -m sweep=table8   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend,SumoAnts,SumoHumans
      method: ppo,ere,necsa
      seed: 0,1,2,3,4
