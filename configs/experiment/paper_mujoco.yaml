# @package _global_
# Paper Table 2 (MuJoCo, DDPG with Imp-PER); pick the task with env=..., e.g.
#   impper-train experiment=paper_mujoco env=hopper replay=impper
defaults:
  - override /algo: ddpg

algo:
  lr: 1e-4                  # Table 2 (both networks)
  actor_lr: 1e-4
  adam_eps: 1e-4
  grad_clip: 5.0            # section 4.1
  target_tau: 0.01          # section 4.1
  ou_sigma: 0.2             # Table 2
  ou_theta: 0.15            # Table 2
replay:
  capacity: 10_000          # Table 2
  batch_size: 32            # Table 2
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  refit_every: 10_000       # K, section 4.1
  predict_every: 10_000     # D, section 4.1
  refresh_every: 10_000
collector:
  total_frames: 1_000_000   # the paper plots 1e6 steps for MuJoCo
  frames_per_batch: 1
  init_random_frames: 10_000
  updates_per_batch: 1
eval:
  every_frames: 10_000
  episodes: 10
  max_steps: 1_000
  stop_return: null
logger:
  every_frames: 5_000
checkpoint:
  every_frames: 100_000
