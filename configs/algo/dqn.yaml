# Double DQN (van Hasselt et al.), small-task defaults; paper values in experiment/paper_atari.
defaults:
  - /algo_dqn_schema@_here_          # trainers/config.py:DQNConfig
  - _self_

name: dqn
gamma: 0.99
lr: 1e-3                  # Adam
adam_eps: 1e-4            # paper Table 1
fused_adam: true          # PyTorch's fused Adam kernel; false: its default loop (trainers/agent.py)
grad_clip: 10.0           # max grad norm, paper Table 1
hidden: [64, 64]
loss_function: l2         # paper eq. 12
double_dqn: true
target_update_every: 250  # gradient steps (paper: 40,000 on Atari)
eps_start: 1.0
eps_end: 0.02
eps_frames: 20_000        # env steps of linear epsilon decay
