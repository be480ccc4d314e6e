# Real-priority PER (paper Fig. 2 upper bound): every refresh_every steps every stored
# priority is replaced by its fresh value (a full sweep), then PER as usual.
kind: oracle
capacity: 10_000
batch_size: 32
alpha: 0.6
beta: 0.4
beta_end: 1.0
refresh_every: 10         # training steps between full sweeps (1 = exact, O(memory) per step)
