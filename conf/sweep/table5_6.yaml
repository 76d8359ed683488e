# @package _global_
# Tables 5 and 6 (best win / non-loss rates): ERE, Gleave et al. (PPO), Guo et al., Wu et al.
# x four games x 5 seeds at the paper's scale, 80 jobs. guo and wu need objective=guo / objective=wu.
#   python -m torchrl_ere.train -m sweep=table5_6   # add hydra/launcher=joblib or submitit_slurm_cluster
defaults:
  - override /experiment: paper

hydra:
  sweeper:
    params:
      env: YouShallNotPassHumans,KickAndDefend,SumoAnts,SumoHumans
      method: ere,ppo,guo,wu
      seed: 0,1,2,3,4
