# Rank-based LaBER (beyond the paper; issue #49): rank-based PER (replay=per_rank) whose batch is
# kept from factor x batch_size candidates, drawn by the stored rank law, by their fresh |td| (one
# no-grad pass): each candidate's fresh rank is estimated as the rank an update would give it, and
# batch_size are kept in proportion to rank_hat^-alpha / p_j, weighted (q_hat/p_min)^-beta; the
# candidates' fresh |td| are then written as their priorities (write_candidates). replay/rank_laber.py,
# docs/method.md section 6. Needs replay.backend=local (the draw runs the learner's network).
defaults:
  - base
  - /rank_laber_sampler_node@sampler   # RankLaBERSampler's own defaults (factor, write_candidates)
  - _self_

name: laber_rank
sampler:
  _target_: torchrl_impper.RankLaBERSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}             # not read by the ranks
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.LaBERSchedule
  _partial_: true           # the trainer hands over the buffer and loss.td_error
  sweep_batch_size: ${..sweep_batch_size}
  device: ${device}
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: per           # the sampler's priority_weight: (q_hat_j / p_min)^-beta
