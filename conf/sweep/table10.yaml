# @package _global_
# Table 10 (Figure 7): episodic feedback (ere) vs historical score x four games x 5 seeds, 40 jobs.
#   python -m torchrl_ere.train -m sweep=table10   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend,SumoAnts,SumoHumans
      revision: ere,ere_historical_score
      seed: 0,1,2,3,4
