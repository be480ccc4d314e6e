# TD3 (Fujimoto et al. 2018, "Addressing Function Approximation Error in Actor-Critic Methods"),
# with the defaults of the authors' reference code (github.com/sfujim/TD3, main.py) that TorchRL's
# recipe also uses (sota-implementations/td3/config.yaml): Adam 3e-4, batch 256, tau 0.005,
# 256x256 ReLU MLPs, two critics, target policy noise 0.2 clipped at 0.5, policy and target
# updates every 2 critic updates, Gaussian exploration noise 0.1, 25k random frames, memory 1e6.
# The memory, batch and random frames live in replay/collector: experiment/mujoco_td3 sets them.
defaults:
  - /algo_td3_schema@_here_          # trainers/config.py:TD3Config
  - _self_

name: td3
gamma: 0.99
lr: 3e-4                  # critics (Adam)
actor_lr: 3e-4
adam_eps: 1e-8
fused_adam: true          # PyTorch's fused Adam kernel; false: its default loop (trainers/agent.py)
grad_clip: 1e6            # no clipping in the paper: a norm no gradient reaches
hidden: [256, 256]
loss_function: l2
target_tau: 0.005
num_critics: 2
policy_noise: 0.2         # target policy smoothing (in action units; MuJoCo actions lie in [-1, 1])
noise_clip: 0.5
policy_delay: 2           # critic updates per actor and target update
exploration_noise: 0.1    # sigma of the Gaussian added to the collector's actions
weight_actor: false
