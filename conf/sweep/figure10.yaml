# @package _global_
# Figure 10 (Appendix A.3.2): group size n = 50, 100, 150, 200, 300 x four games x 5 seeds, 100 jobs.
#   python -m torchrl_ere.train -m sweep=figure10   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend,SumoAnts,SumoHumans
      revision.group_size: 50,100,150,200,300
      seed: 0,1,2,3,4
