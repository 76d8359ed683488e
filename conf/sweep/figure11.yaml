# @package _global_
# Figure 11: Guo et al. and Wu et al. with and without ERE's revision, YouShallNotPassHumans and
# KickAndDefend x 5 seeds, 40 jobs. Needs objective=guo / objective=wu.
#   python -m torchrl_ere.train -m sweep=figure11   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend
      revision: ere,none
      objective: guo,wu
      seed: 0,1,2,3,4
