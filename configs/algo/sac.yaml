# SAC v2 (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", Table 1), the
# values TorchRL's own MuJoCo recipe uses (sota-implementations/sac/config.yaml, torchrl 0.14):
# Adam 3e-4 for actor, critics and temperature, batch 256, tau 0.005, 256x256 ReLU MLPs, two
# critics, alpha_init 1.0 with target entropy -|A|, 25k random frames, memory 1e6, one update per
# env step. The memory, batch and random frames live in replay/collector: experiment/mujoco_sac
# sets them.
defaults:
  - /algo_sac_schema@_here_          # trainers/config.py:SACConfig
  - _self_

name: sac
gamma: 0.99
lr: 3e-4                  # critics and temperature (Adam)
actor_lr: 3e-4
adam_eps: 1e-8            # TorchRL's recipe (torch's default)
fused_adam: true          # PyTorch's fused Adam kernel; false: its default loop (trainers/agent.py)
grad_clip: 1e6            # no clipping in the paper: a norm no gradient reaches
hidden: [256, 256]
loss_function: l2
target_tau: 0.005         # soft target update (polyak 0.995)
num_critics: 2
alpha_init: 1.0
weight_actor: false       # replay weights on the critics' TD loss only
