# Imp-PER. Scaled for small tasks: the paper's K = 1e5 / D = 1e4 (Atari) would refit only once or
# never in a 60k-step CartPole run, so K and D are scaled with the run length (about 50 refits and
# 500 predictions per run). experiment/paper_* restore the paper's values.
kind: impper
capacity: 10_000
batch_size: 32
alpha: 0.6
beta: 0.4
beta_end: 1.0
refit_every: 1_000        # K, training steps between sweeps of the whole memory
predict_every: 100        # D, training steps between sum predictions
num_fragments: 16         # M, rows per sweep (paper: not given)
rho_sum: 0.3              # rho_1, paper
rho_min: 0.3              # rho_2, paper
feature: timestamp        # paper: x2 = sum of timestamps; "age" = sum of ages
stamp: last_write         # tau_i = step of the last priority write
history: 4                # sweeps of fragment rows kept for the least squares
tau_min: 0.0              # paper
tau_max: null             # null = sqrt(batch_size), paper
