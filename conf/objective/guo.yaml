# torchrl_ere.training.objectives.ObjectiveConfig: Guo et al. 2021, the clipped surrogate on
# norm(A_adv) - norm(A_victim) with a second critic for the victim's reward; their PPO's value
# coefficient (both critics) and linear learning-rate decay
name: guo
critic_coeff: 0.2
lr_schedule: linear
