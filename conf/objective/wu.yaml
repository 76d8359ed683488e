# torchrl_ere.training.objectives.ObjectiveConfig: Wu et al. 2021, PPO plus the victim-action deviation
# term (coefficients in objective.wu: coeff -0.06, ratio 1, the dataclass defaults)
name: wu
