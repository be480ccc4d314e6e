# Rank-based Imp-PER (beyond the paper, its first open problem): rank-based PER's sampling
# (replay=per_rank) corrected by w * v with q_j = rank_fresh(j)^-alpha / Z_N, Z_N exact from the
# memory's size, and rank_fresh(j) estimated from the sampled item's fresh |td| against the
# survival sketch of the last sweep's fresh errors (replay/rank_impper.py; docs/method.md,
# "Rank-based Imp-PER"). Every refit_every (K) steps a sweep refits the sketch; predict_every is
# not read (nothing to predict: Z_N and min_q are exact).
defaults:
  - base
  - /impper_schedule_node@schedule   # ImpPERSchedule's arguments with its defaults (sweep_fraction, ...)
  - /impper_loss_node@loss           # ImpPERLoss's (tau_min, tau_max)
  - _self_

name: impper_rank
sampler:
  _target_: torchrl_impper.RankImpPERSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}             # not read by the ranks; and resort_after (default 1), sketch_size (128)
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.ImpPERSchedule
  _partial_: true           # the trainer hands over the buffer and loss.td_error
  refit_every: ${..refit_every}
  predict_every: ${..predict_every}
  sweep_batch_size: ${..sweep_batch_size}
  device: ${device}
  sweep_seed: ${seed}
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: impper_rank   # w * v with the estimated fresh ranks
