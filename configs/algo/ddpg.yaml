# DDPG (Lillicrap et al.): paper Table 2 values where given.
defaults:
  - /algo_ddpg_schema@_here_         # trainers/config.py:DDPGConfig
  - _self_

name: ddpg
gamma: 0.99
lr: 1e-3                  # critic Adam learning rate
actor_lr: 1e-4
adam_eps: 1e-4
fused_adam: true          # PyTorch's fused Adam kernel; false: its default loop (trainers/agent.py)
grad_clip: 5.0            # paper Table 2
hidden: [256, 256]
loss_function: l2
target_tau: 0.01          # soft target update, paper
ou_sigma: 0.2             # paper
ou_theta: 0.15            # paper
noise_frames: 1_000_000   # env steps over which the OU noise scale anneals (TorchRL's OU module)
weight_actor: false       # Imp-PER weights on the critic only
