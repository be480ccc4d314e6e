# Org-PER: TorchRL's PrioritizedSampler, weights (p/p_min)^-beta, beta annealed to beta_end.
kind: per
capacity: 10_000
batch_size: 32
alpha: 0.6
beta: 0.4
beta_end: 1.0
