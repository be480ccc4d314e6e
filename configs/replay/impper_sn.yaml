# Self-normalised Imp-PER (a variant beyond the paper): PER's sampling with Imp-PER's sampler,
# and u_j = w_j v_j / mean_batch(w v), where w_j = clip(r_j / mean_batch(r), tau_min, tau_max),
# r_j = (|d_j| + eps)^alpha / p_j, and v_j = (P_j / min_batch P)^-beta
# (objectives/weights.py: self_normalised_terms). The predicted sum Z~ and min_q cancel, so
# there is no sum model to fit and no sweep: the schedule does nothing. Against replay=impper it
# shows whether the sum model earns its cost.
defaults:
  - base
  - /impper_loss_node@loss           # ImpPERLoss's arguments with its defaults (tau_min, tau_max)
  - _self_

name: impper_sn
sampler:
  _target_: torchrl_impper.ImpPERSampler
  _partial_: true
  max_capacity: ${..capacity}
  alpha: ${..alpha}
  beta: ${..beta}
  eps: ${..eps}
writer:
  _target_: torchrl_impper.TimestampWriter
  _partial_: true
schedule:
  _target_: torchrl_impper.ReplaySchedule   # no sweep, no refit: Z~ is never read
loss:
  _target_: torchrl_impper.ImpPERLoss
  _partial_: true
  correction: impper_sn       # tau_min, tau_max truncate the self-normalised ratio, as replay=impper
