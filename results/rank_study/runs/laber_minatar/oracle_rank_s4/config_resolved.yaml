algo:
  name: dqn
  gamma: 0.99
  lr: 0.00025
  adam_eps: 0.0001
  fused_adam: true
  grad_clip: 10.0
  hidden:
  - 64
  - 64
  loss_function: smooth_l1
  double_dqn: true
  target_update_every: 1000
  eps_start: 1.0
  eps_end: 0.1
  eps_frames: 55000
env:
  name: MinAtar/Breakout-v0
  kind: minatar
  frame_skip: 4
  noop_max: 30
  max_episode_steps: null
  'n': 10
  solved_return: null
  eval_max_steps: 5000
replay:
  name: oracle_rank
  capacity: 100000
  batch_size: 32
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  eps: 1.0e-06
  backend: local
  tree: auto
  refit_every: 2000
  predict_every: 200
  refresh_every: 2000
  sweep_batch_size: 1024
  n_steps: 1
  memory: frames
  storage:
    _target_: torchrl_impper.GatherStorage
    _partial_: true
    max_size: 100000
    exclude:
    - episode_reward
    - step_count
    - is_init
    - collector
    - action_value
    - chosen_action_value
  sampler:
    _target_: torchrl_impper.RankBasedSampler
    _partial_: true
    max_capacity: 100000
    alpha: 0.6
    beta: 0.4
    eps: 1.0e-06
  writer:
    _target_: torchrl_impper.TimestampWriter
    _partial_: true
  schedule:
    _target_: torchrl_impper.RealPrioritySchedule
    _partial_: true
    refresh_every: 2000
    sweep_batch_size: 1024
    device: cpu
  loss:
    _target_: torchrl_impper.ImpPERLoss
    _partial_: true
    correction: per
logger:
  backend: csv
  every_frames: 1000
  project: torchrl-impper
collector:
  total_frames: 100000
  frames_per_batch: 10
  init_random_frames: 5000
  updates_per_batch: 10
  backend: local
  num_workers: 1
  num_envs: 1
  kind: auto
eval:
  every_frames: 10000
  episodes: 10
  max_steps: 5000
  stop_return: null
  env_seed_offset: 1
  reseed_stride: 1000
checkpoint:
  every_frames: 0
  keep_last: 2
  trust_pickle: false
ray:
  address: null
  num_cpus: null
  worker_cpus: 1.0
  buffer_cpus: 0.0
  log_to_driver: true
compile:
  compile: false
  compile_mode: null
  guards: all
seed: 4
device: cpu
num_threads: 1
resume: false
progress: false
