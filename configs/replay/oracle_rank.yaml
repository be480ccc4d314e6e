# Rank oracle: rank-based PER (replay=per_rank) whose ranks are made fresh every refresh_every (R)
# steps: a sweep writes every fresh |td| and the sampler re-sorts, so just after each refresh it
# draws from the exact rank law of the fresh errors. The upper bound rank-based Imp-PER's
# correction aims at, at O(memory) network evaluations per refresh.
defaults:
  - base
  - _self_

name: oracle_rank
sampler:
  _target_: torchrl_impper.RankBasedSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.RealPrioritySchedule
  _partial_: true           # the trainer hands over the buffer and loss.td_error
  refresh_every: ${..refresh_every}
  sweep_batch_size: ${..sweep_batch_size}
  device: ${device}
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: per
