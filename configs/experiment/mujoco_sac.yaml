# @package _global_
# SAC at its standard MuJoCo settings (algo/sac.yaml cites them), 1e6 frames:
#   impper-train experiment=mujoco_sac env=hopper replay=impper
defaults:
  - override /algo: sac
  - override /env: hopper

replay:
  capacity: 1_000_000
  batch_size: 256
collector:
  total_frames: 1_000_000
  frames_per_batch: 1
  init_random_frames: 25_000
  updates_per_batch: 1
eval:
  every_frames: 10_000
  episodes: 10
  max_steps: 1_000
  stop_return: null
compile:
  compile: true             # the learner's step through torch.compile, Adam included (docs/training.md)
