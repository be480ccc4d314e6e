# @package _global_
# A few seconds of everything: CI smoke runs (impper-train debug=smoke ...).
collector:
  total_frames: 400
  frames_per_batch: 10
  init_random_frames: 100
  updates_per_batch: 2
replay:
  capacity: 300
  batch_size: 16
  refit_every: 20
  predict_every: 5
  refresh_every: 5
  sweep_batch_size: 128
eval:
  every_frames: 200
  episodes: 1
  max_steps: 200
logger:
  every_frames: 100
checkpoint:
  every_frames: 200
progress: false
compile:
  compile: false           # a few hundred steps: compiling would take longer than the run (and the
                           # MuJoCo presets turn it on)
