# LaBER (Lahire et al., ICML 2022, "Large Batch Experience Replay"), the LaBER-mean variant
# (cpprb's LaBERmean): each step draws factor x batch_size items uniformly, computes their fresh
# |td| in one no-grad pass, keeps batch_size of them in proportion to |td| + eps and weights
# them by mean(p) / p_j (replay/laber.py). Fresh priorities at factor x batch_size forward passes
# per step; nothing is stored between steps, so alpha, beta and the cadences are not read. Needs
# replay.backend=local (the draw runs the learner's network).
defaults:
  - base
  - /laber_sampler_node@sampler      # LaBERSampler's arguments with its defaults (factor)
  - _self_

name: laber
sampler:
  _target_: torchrl_impper.LaBERSampler
  _partial_: true
  eps: ${..eps}             # and factor (LaBERSampler's default 4 = m, the paper's on Atari and
                            # MinAtar): the large batch is m x batch_size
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
  correction: per           # the sampler's priority_weight: mean(p) / p_j
