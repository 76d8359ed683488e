# @package _global_
# Table 11 (Figure 8): two-case (ere) vs all-case revision x four games x 5 seeds, 40 jobs.
#   python -m torchrl_ere.train -m sweep=table11   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend,SumoAnts,SumoHumans
      revision: ere,ere_all_case
      seed: 0,1,2,3,4
