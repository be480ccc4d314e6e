# Org-PER: TorchRL's PrioritizedSampler, weights (p/p_min)^-beta, beta annealed to beta_end.
defaults:
  - base
  - _self_

name: per
sampler:
  _target_: torchrl_impper.CheckedPrioritizedSampler  # TorchRL's PrioritizedSampler; refuses NaN/inf/negative priorities
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.ReplaySchedule
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: per                            # TorchRL's PER weight (p_j / p_min)^-beta
