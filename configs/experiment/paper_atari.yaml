# @package _global_
# Paper Table 1 (Atari, Double DQN with Imp-PER); pick the game with env=..., e.g.
#   impper-train experiment=paper_atari env=pong replay=impper
# Not runnable on a 2-core CPU in reasonable time: 1.5e7 steps; see docs for cluster commands.
defaults:
  - override /algo: dqn

algo:
  lr: 1e-4                  # Table 1
  adam_eps: 1e-4            # section 4.1
  grad_clip: 10.0           # section 4.1
  target_update_every: 10_000   # Table 1's "Target Q" 40,000, counted in agent steps as OpenAI baselines'
                                # deepq (target_network_update_freq, checked against t, the env step):
                                # 40,000 / 4 agent steps per gradient step (this key counts gradient steps)
  eps_start: 1.0
  eps_end: 0.01             # baselines' DDQN
  eps_frames: 1_000_000     # baselines' DDQN: 10% of 1e7 steps
  loss_function: l2         # eq. 12
replay:
  capacity: 1_000_000       # Table 1
  batch_size: 32            # Table 1
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  refit_every: 100_000      # K, section 4.1
  predict_every: 10_000     # D, section 4.1
  refresh_every: 100_000    # oracle: one sweep per K (the paper's ATDC-PER refreshes every step)
  sweep_batch_size: 4096    # rho_1 = rho_2 = 0.3 (section 4.1) are ImpPERSampler's defaults
collector:
  total_frames: 15_000_000  # agent steps (1.5e7, Tables 5-7)
  frames_per_batch: 4
  init_random_frames: 50_000
  updates_per_batch: 1      # one gradient step per 4 agent steps (baselines' DDQN train_freq=4)
eval:
  every_frames: 250_000
  episodes: 10
  max_steps: 27_000         # 108k frames at frame skip 4
  stop_return: null
logger:
  every_frames: 10_000
checkpoint:
  every_frames: 500_000
compile:
  compile: false            # the Nature CNN is not measured compiled here: compile.compile=true to try it
