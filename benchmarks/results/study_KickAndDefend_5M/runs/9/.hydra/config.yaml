env:
  name: KickAndDefend
  adversary_agent: null
  reward: sparse
  anneal_frames: 0
  autocontact: false
  physics: mujoco
victim:
  spec: zoo:1
  deterministic: false
  masked: false
  mask_relxy: recompute
  zoo_dir: null
revision:
  name: ere
  mode: two_case
  k: 3
  group_size: 100
  eps: 0.1
  pad: null
  unfinished: hold
  necsa:
    grid_num: 6
    low: -6.0
    high: 6.0
    proj_dim: 24
    action: false
    action_low: -1.0
    action_high: 1.0
    scale: 10.0
  _target_: null
memory:
  hidden: 256
  mlp: 512
  encoder: identity
  proj_dim: 64
  fit_steps: null
  fit_batch_size: 1024
  lr: 0.001
objective:
  name: ppo
  clip_epsilon: 0.2
  clip_value: true
  entropy_coeff: 0.0
  critic_coeff: 0.5
  normalize_advantage: true
  lr_schedule: constant
  guo:
    victim_coeff: 1.0
  wu:
    coeff: -0.06
    ratio: 1.0
    surrogate_hidden:
    - 64
    - 64
    model_hidden:
    - 64
    - 64
    surrogate_lr: 0.001
    model_lr: 0.0003
    model_margin: 1.0
ppo:
  lr: 0.0003
  adam_eps: 1.0e-05
  epochs: 4
  num_minibatches: 4
  gamma: 0.99
  gae_lambda: 0.95
  max_grad_norm: 0.5
  hidden:
  - 64
  - 64
  init_log_std: 0.0
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
  clip_reward: 10.0
logger:
  backend: jsonl
  project: torchrl_ere
  wandb_mode: offline
experiment:
  total_frames: 5013504
  frames_per_batch: 16384
  collector: single
  workers: 1
  games_per_worker: 128
  total_games: null
  threads_per_worker: 1
  checkpoint_every: 3
  checkpoint_minutes: 10.0
  stop_after: null
  window: 100
  progress_bar: false
  threads: 1
seed: 4
device: cpu
resume: false
resume_from: null
