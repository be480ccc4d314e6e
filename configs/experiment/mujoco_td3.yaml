# @package _global_
# TD3 at its standard MuJoCo settings (algo/td3.yaml cites them), 1e6 frames:
#   impper-train experiment=mujoco_td3 env=hopper replay=impper
defaults:
  - override /algo: td3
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
  compile: true             # the learner's loss and backward through torch.compile (TD3's Adams stay eager) (docs/training.md)
