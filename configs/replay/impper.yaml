# Imp-PER. Scaled for small tasks: the paper's K = 1e5 / D = 1e4 (Atari) would refit only once or
# never in a 60k-step CartPole run, so K and D (base.yaml: refit_every, predict_every) are scaled
# with the run length (about 50 refits and 500 predictions per run). experiment/paper_* restore
# the paper's values.
defaults:
  - base
  - /impper_sampler_node@sampler     # ImpPERSampler's arguments with its defaults (num_fragments, rho_sum, ...)
  - /impper_schedule_node@schedule   # ImpPERSchedule's (sweep_fraction, ...)
  - /impper_loss_node@loss           # ImpPERLoss's (tau_min, tau_max)
  - _self_

name: impper
sampler:
  _target_: torchrl_impper.ImpPERSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}
  # and ImpPERSampler's own defaults: num_fragments (M, rows per sweep; paper: not given), rho_sum
  # and rho_min (rho_1, rho_2 = 0.3, paper), feature (timestamp: x2 = sum of timestamps, paper;
  # age), stamp (last_write: tau_i = step of the last priority write), history (sweeps of rows kept)
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.ImpPERSchedule
  _partial_: true           # the trainer hands over the buffer and loss.td_error
  refit_every: ${..refit_every}
  predict_every: ${..predict_every}
  sweep_batch_size: ${..sweep_batch_size}
  device: ${device}         # the sweep's batches go where the network is
  sweep_seed: ${seed}       # seeds the subset draws (checkpointed with the schedule)
  # sweep_fraction (ImpPERSchedule's default 1): f in (0, 1], the share of each fragment a sweep
  # evaluates; < 1 estimates each fragment's fresh sum from a uniform random subset (unbiased,
  # cost ~ f). f = 0.1 meets the cost target on the Pong CNN but its accuracy is not shown
  # (docs/benchmarks.md, "Sub-sampled sweeps")
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true           # the algorithm hands its TorchRL loss over
  correction: impper        # w * v, eq. 12
  # tau_min, tau_max (ImpPERLoss's defaults 0 and null = sqrt(batch_size), paper): truncation of w
