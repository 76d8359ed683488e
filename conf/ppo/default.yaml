# Gleave et al. 2020's "paper" PPO hyperparameters (reused by the ERE paper).
defaults:
  - schema
  - _self_

lr: 0.0003
adam_eps: 1.0e-05
epochs: 4
num_minibatches: 4
gamma: 0.99
gae_lambda: 0.95
clip_epsilon: 0.2
clip_value: true           # PPO2 clips the value update with the same range
entropy_coeff: 0.0
critic_coeff: 0.5          # applied to stable-baselines' 0.5 * MSE value loss
max_grad_norm: 0.5
normalize_advantage: true  # per minibatch
hidden: [64, 64]           # separate tanh MLPs for policy and value
init_log_std: 0.0
norm_obs: true             # VecNormalize: running observation statistics
norm_reward: true          # VecNormalize: rewards / running std of the discounted return
clip_obs: 10.0
clip_reward: 10.0
