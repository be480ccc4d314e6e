# @package _global_
# Paper Table 2 and section 4.1 (MuJoCo, DDPG with Imp-PER); pick the task with env=..., e.g.
#   impper-train experiment=paper_mujoco env=hopper replay=impper
# Each value cites its source; "not in the paper" marks this project's choice (docs/ddpg.md).
defaults:
  - override /algo: ddpg

algo:
  gamma: 0.99               # Table 2, gamma
  lr: 1e-4                  # Table 2, eta (one learning rate; used for both networks)
  actor_lr: 1e-4            # Table 2, eta
  adam_eps: 1e-4            # not given for DDPG; section 4.1 gives 0.0001 for DDQN's Adam
  grad_clip: 5.0            # section 4.1, "norm clipped by 5"
  target_tau: 0.01          # section 4.1, "updated by momentum with 0.01"
  ou_sigma: 0.2             # Table 2, noise sigma
  ou_theta: 0.15            # Table 2, noise theta
  noise_frames: null        # Table 2 gives OU theta and sigma and no annealing: the scale stays 1
  # hidden: algo/ddpg.yaml's 256x256; the paper's Figure 9 (after DDPG + PER [12]) has no legible
  # sizes in the text (docs/ddpg.md)
replay:
  capacity: 10_000          # Table 2, memory
  batch_size: 32            # Table 2
  alpha: 0.6                # Table 2
  beta: 0.4                 # Table 2, 0.4 -> 1.0
  beta_end: 1.0             # Table 2
  refit_every: 10_000       # K, section 4.1 ("training period of the prediction model ... 10^4")
  predict_every: 10_000     # D, section 4.1 (rho_1 = rho_2 = 0.3: ImpPERSampler's defaults)
  refresh_every: 10_000     # the oracle's R (not in the paper; issue #20's study uses 100)
collector:
  total_frames: 1_000_000   # Fig. 14 plots about 1e6 steps
  frames_per_batch: 1       # one update per environment step (DDPG + PER [12])
  init_random_frames: 10_000  # not in the paper: one memory of uniform-random actions first
  updates_per_batch: 1
eval:
  every_frames: 10_000      # not in the paper (it reports the mean of the last 150 episodes)
  episodes: 10
  max_steps: 1_000          # gymnasium's MuJoCo time limit
  stop_return: null
logger:
  every_frames: 5_000
checkpoint:
  every_frames: 100_000
compile:
  compile: true             # not in the paper: the learner's step through torch.compile (docs/training.md)
