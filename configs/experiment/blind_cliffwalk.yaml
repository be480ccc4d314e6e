# @package _global_
# The Blind Cliffwalk positive control (Schaul et al. 2016, section 3.1, Fig. 1; issue #12), as
# scripts/studies/cliffwalk_study.py runs it: a linear Q on the one-hot state, learnt from a memory that
# holds every transition (envs.blind_cliffwalk_memory, filled once by the script; no collector
# runs), Q-learning without a target network. The script sets env.n, algo.gamma = 1 - 1/n (the
# paper's) and replay.capacity = 2^(n+1) - 2 (the memory's size).
defaults:
  - override /algo: dqn
  - override /env: blind_cliffwalk

algo:
  lr: 0.01                    # Adam. Calibrated once at n = 8 on seeds 100-101 (not the study's):
                              # of 0.003 / 0.01 / 0.03, the smallest sum of uniform's and PER's
                              # median updates (results/cliffwalk_study/cliffwalk_calibration/, results.md 6)
  adam_eps: 1e-8              # Adam's default: the project's 1e-4 damps the small gradients of
                              # a linear Q on rewards of 0 and 1
  grad_clip: 1_000.0          # the paper clips nothing; kept only because the trainer clips
  loss_function: l2
  double_dqn: false           # Q-learning, as the paper's
  target_update_every: 1      # a target copy after every update: no target network
replay:
  batch_size: 8               # calibrated once before the study (docs/results.md, the Cliffwalk's design)
  beta_end: ${.beta}          # a fixed memory has no run length to anneal over: beta stays 0.4
  refit_every: 100            # K: one sweep of the 2^(n+1) items per 100 updates
  predict_every: 10           # D = K / 10
  refresh_every: 1            # oracle: the exact fresh priorities at every update
collector:
  total_frames: 1_000         # unused by the study (it fills the memory itself); keeps the
  frames_per_batch: 10        # trainer's build valid
  init_random_frames: 10
eval:
  stop_return: null
progress: false
compile:
  compile: false              # a linear Q and runs of a few thousand updates: compiling would cost more than it saves
