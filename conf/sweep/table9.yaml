# @package _global_
# Table 9 (Figure 6/9): pattern length k = 1 (state), 3, 5, 7, 10, 20 x four games x 5 seeds, 120 jobs.
#   python -m torchrl_ere.train -m sweep=table9   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend,SumoAnts,SumoHumans
      revision.k: 1,3,5,7,10,20
      seed: 0,1,2,3,4
