# @package _global_
# Scaled DDPG preset for InvertedPendulum / InvertedDoublePendulum on a 2-core CPU.
# K = D = 1e4 (paper) would refit a handful of times in 50k steps; scaled to K=1000, D=100.
defaults:
  - override /algo: ddpg
  - override /env: inverted_pendulum

replay:
  capacity: 10_000          # Table 2
  batch_size: 64
  refit_every: 1_000
  predict_every: 100
  refresh_every: 10
collector:
  total_frames: 50_000
  frames_per_batch: 10
  init_random_frames: 1_000
  updates_per_batch: 10
algo:
  noise_frames: 50_000      # OU noise annealed over the whole run
eval:
  every_frames: 5_000
  episodes: 5
  max_steps: 1_000
  stop_return: null
compile:
  compile: false            # compiled, DDPG's 256x256 step was no faster on Walker2d (docs/benchmarks.md) and
                            # these runs are short: the compile would not pay
