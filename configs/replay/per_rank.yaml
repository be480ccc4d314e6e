# Rank-based PER (Schaul et al., 2016): P(i) = rank(i)^-alpha / Z_N, items ranked by stored |td|
# (rank 1 the largest), one draw from each of batch_size segments of equal mass; re-sorted once the
# priority writes since the last sort number the memory's size (replay/rank.py). Weights
# (p/p_min)^-beta, beta annealed to beta_end. Schaul et al. use alpha = 0.7, beta = 0.5 here;
# this file keeps base.yaml's shared values, so that a sweep changes one thing: set replay.alpha.
defaults:
  - base
  - _self_

name: per_rank
sampler:
  _target_: torchrl_impper.RankBasedSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}             # not read by the ranks; and resort_after (default 1)
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.ReplaySchedule
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: per           # the sampler's priority_weight: (p_j / p_min)^-beta
