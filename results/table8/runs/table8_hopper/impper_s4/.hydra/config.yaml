algo:
  name: ddpg
  gamma: 0.99
  lr: 0.0001
  adam_eps: 0.0001
  fused_adam: true
  grad_clip: 5.0
  hidden:
  - 256
  - 256
  loss_function: l2
  actor_lr: 0.0001
  target_tau: 0.01
  weight_actor: false
  ou_sigma: 0.2
  ou_theta: 0.15
  noise_frames: null
env:
  name: Hopper-v5
  kind: mujoco
  frame_skip: 4
  noop_max: 30
  max_episode_steps: null
  'n': 10
  solved_return: 3800.0
  eval_max_steps: 1000
replay:
  name: impper
  capacity: 10000
  batch_size: 32
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  eps: 1.0e-06
  backend: local
  refit_every: 10000
  predict_every: 10000
  refresh_every: 10
  sweep_batch_size: 1024
  n_steps: 1
  memory: frames
  storage:
    _target_: torchrl_impper.GatherStorage
    _partial_: true
    max_size: ${..capacity}
    exclude:
    - episode_reward
    - step_count
    - is_init
    - collector
    - action_value
    - chosen_action_value
  sampler:
    max_capacity: ${..capacity}
    alpha: ${..alpha}
    beta: ${..beta}
    eps: ${..eps}
    num_fragments: 16
    rho_sum: 0.3
    rho_min: 0.3
    feature: timestamp
    stamp: last_write
    history: 4
    reduction: max
    max_priority_within_buffer: false
    _partial_: true
    _target_: torchrl_impper.ImpPERSampler
  writer:
    _target_: torchrl_impper.TimestampWriter
    _partial_: true
  schedule:
    refit_every: ${..refit_every}
    predict_every: ${..predict_every}
    sweep_batch_size: ${..sweep_batch_size}
    device: ${device}
    sweep_fraction: 1.0
    sweep_seed: ${seed}
    _partial_: true
    _target_: torchrl_impper.ImpPERSchedule
  loss:
    correction: impper
    tau_min: 0.0
    tau_max: null
    _partial_: true
    _target_: torchrl_impper.ImpPERLoss
logger:
  backend: csv
  every_frames: 5000
  project: torchrl-impper
collector:
  total_frames: 300000
  frames_per_batch: 1
  init_random_frames: 10000
  updates_per_batch: 1
  backend: local
  num_workers: 1
  num_envs: 1
  kind: auto
eval:
  every_frames: 10000
  episodes: 20
  max_steps: 1000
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
  compile: true
  compile_mode: null
seed: 4
device: cpu
num_threads: 1
resume: false
progress: false
