# @package _global_
# Double DQN on MinAtar with the DQN settings of Young & Tian (2019, "MinAtar: An Atari-Inspired
# Testbed for Thorough and Reproducible Reinforcement Learning Experiments", arXiv:1903.03176,
# section 5 and the package's examples/dqn.py), scaled to a budget of 1e5 frames per run (the
# paper: 5e6). Pick the game with env=..., e.g.
#   impper-train experiment=minatar_small env=minatar_seaquest replay=per
# The memory holds every frame of the run (1e5 transitions): the observations take
# 2 x C x 10 x 10 float32 each, 0.32 GB for Breakout (C = 4) to 0.8 GB for Seaquest (C = 10),
# in memory and in each checkpoint.
defaults:
  - override /algo: dqn
  - override /env: minatar_breakout

algo:
  gamma: 0.99                 # paper
  lr: 2.5e-4                  # paper's step size; the paper steps centered RMSProp (momentum 0.95,
                              # squared-gradient decay 0.95, min squared gradient 0.01), the trainer Adam
  adam_eps: 1e-4              # project default: RMSProp's 0.01 has no Adam counterpart
  grad_clip: 10.0             # paper: none; the Huber loss bounds the gradient, the clip rarely acts
  loss_function: smooth_l1    # paper's code: Huber loss
  double_dqn: true            # the project's Double DQN; the paper runs DQN (algo.double_dqn=false)
  target_update_every: 1_000  # paper: a target copy every 1,000 updates
  eps_start: 1.0              # paper
  eps_end: 0.1                # paper
  eps_frames: 55_000          # env steps, counted from the first frame: the 5,000 random ones, then
                              # 50,000 of linear decay (paper: 100,000 after the random ones, of 5e6)
replay:
  capacity: 100_000           # paper
  batch_size: 32              # paper
  refit_every: 2_000          # K: about 50 sweeps per run, as the CartPole default (paper Atari: 1e5)
  predict_every: 200          # D = K / 10, as in the paper (1e4)
  refresh_every: 2_000        # oracle: one full refresh per K (a refresh sweeps all 1e5 transitions)
collector:
  total_frames: 100_000       # env steps (paper: 5,000,000)
  frames_per_batch: 10
  init_random_frames: 5_000   # paper: 5,000 uniformly random frames before learning
  updates_per_batch: 10       # one gradient step per frame, as the paper
eval:
  every_frames: 10_000
  episodes: 10
  max_steps: 5_000            # greedy episodes; Freeway ends itself at 2,500 frames
  stop_return: null
logger:
  every_frames: 1_000
checkpoint:
  every_frames: 50_000
compile:
  compile: false            # the MinAtar CNN is not measured compiled here: compile.compile=true to try it
