hydra:
  run:
    dir: outputs/${env.name}/${method:${revision.name},${revision.mode},${objective.name}}/${victim:${victim.spec},${victim.masked},${victim.deterministic}}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: /work/runs/study_kad5M
    subdir: ${hydra.job.num}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: 2
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: torchrl_ere.train
    header: 'python -m torchrl_ere.train [group=option] [key=value] ... (also the
      torchrl_ere-train script): train an

      adversary with PPO, with or without ERE. No overrides: the main job (SumoAnts,
      ERE against zoo victim 1).

      method=ppo|ere|necsa|guo|wu picks a revision and an objective; -m runs a sweep
      (every job checked first,

      e.g. -m sweep=table8); resume=true hydra.run.dir=<run dir> continues a killed
      run.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      ${help_groups:train}


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra/launcher=joblib
    - hydra.launcher.n_jobs=2
    - hydra.sweep.dir=/work/runs/study_kad5M
    - hydra.mode=MULTIRUN
    task:
    - env=KickAndDefend
    - method=ppo
    - seed=0,1
    - victim.spec=zoo:1
    - experiment.total_frames=5013504
    - experiment.frames_per_batch=16384
    - experiment.games_per_worker=128
    - experiment.threads_per_worker=1
    - experiment.threads=1
    - experiment.progress_bar=false
    - experiment.checkpoint_every=3
  job:
    name: train
    chdir: false
    override_dirname: env=KickAndDefend,experiment.checkpoint_every=3,experiment.frames_per_batch=16384,experiment.games_per_worker=128,experiment.progress_bar=false,experiment.threads=1,experiment.threads_per_worker=1,experiment.total_frames=5013504,method=ppo,seed=0,1,victim.spec=zoo:1
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/study2
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/study2/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      sweep: null
      method: ppo
      experiment: default
      logger: jsonl
      ppo: default
      objective: ppo
      memory: lstm
      revision: none
      victim: zoo
      env: KickAndDefend
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: joblib
      hydra/output: default
  verbose: false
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
  name: none
  mode: none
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
seed: 0
device: cpu
resume: false
resume_from: null
