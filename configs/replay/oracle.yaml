# Real-priority PER (paper Fig. 2 upper bound): every refresh_every steps (base.yaml) every stored
# priority is replaced by its fresh value (a full sweep), then PER as usual.
defaults:
  - base
  - _self_

name: oracle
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
  _target_: torchrl_impper.RealPrioritySchedule
  _partial_: true                            # the trainer hands over the buffer and loss.td_error
  refresh_every: ${..refresh_every}
  sweep_batch_size: ${..sweep_batch_size}
  device: ${device}                          # the sweep's batches go where the network is
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: per
