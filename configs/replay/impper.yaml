# Imp-PER. Scaled for small tasks: the paper's K = 1e5 / D = 1e4 (Atari) would refit only once or
# never in a 60k-step CartPole run, so K and D (base.yaml: refit_every, predict_every) are scaled
# with the run length (about 50 refits and 500 predictions per run). experiment/paper_* restore
# the paper's values.
defaults:
  - base
  - _self_

name: impper
sampler:
  _target_: torchrl_impper.ImpPERSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}
  num_fragments: 16         # M, rows per sweep (paper: not given)
  rho_sum: 0.3              # rho_1, paper
  rho_min: 0.3              # rho_2, paper
  feature: timestamp        # paper: x2 = sum of timestamps; "age" = sum of ages
  stamp: last_write         # tau_i = step of the last priority write
  history: 4                # sweeps of fragment rows kept for the least squares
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
  sweep_fraction: 1.0       # f in (0, 1]: share of each fragment a sweep evaluates; < 1 estimates
                            # each fragment's fresh sum from a uniform random subset (unbiased,
                            # cost ~ f). 1: f = 0.1 meets the cost target on the Pong CNN but its
                            # accuracy is not shown (docs/benchmarks.md, "Sub-sampled sweeps")
  sweep_seed: ${seed}       # seeds the subset draws (checkpointed with the schedule)
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true           # the algorithm hands its TorchRL loss over
  correction: impper        # w * v, eq. 12
  tau_min: 0.0              # lower truncation of w, paper
  tau_max: null             # upper truncation of w; null = sqrt(batch_size), paper
