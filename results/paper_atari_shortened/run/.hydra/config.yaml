algo:
  name: dqn
  gamma: 0.99
  lr: 0.0001
  adam_eps: 0.0001
  grad_clip: 10.0
  hidden:
  - 64
  - 64
  loss_function: l2
  double_dqn: true
  target_update_every: 40000
  eps_start: 1.0
  eps_end: 0.01
  eps_frames: 1000000
env:
  name: ALE/Pong-v5
  kind: atari
  frame_skip: 4
  noop_max: 30
  max_episode_steps: null
  'n': 10
  solved_return: null
  eval_max_steps: 27000
replay:
  name: impper
  capacity: 1000000
  batch_size: 32
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  eps: 1.0e-06
  backend: local
  refit_every: 10000
  predict_every: 1000
  refresh_every: 100000
  sweep_batch_size: 4096
  n_steps: 1
  memory: frames
  storage:
    _target_: torchrl.data.LazyTensorStorage
    _partial_: true
    max_size: ${..capacity}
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
    sweep_fraction: 0.1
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
  every_frames: 10000
  project: torchrl-impper
collector:
  total_frames: 200000
  frames_per_batch: 4
  init_random_frames: 20000
  updates_per_batch: 1
  backend: local
  num_workers: 1
  num_envs: 1
eval:
  every_frames: 100000
  episodes: 10
  max_steps: 27000
  stop_return: null
  env_seed_offset: 1
  reseed_stride: 1000
checkpoint:
  every_frames: 100000
  keep_last: 2
ray:
  address: null
  num_cpus: null
  worker_cpus: 1.0
  buffer_cpus: 0.0
  log_to_driver: true
seed: 0
device: cpu
num_threads: 1
resume: false
progress: false
