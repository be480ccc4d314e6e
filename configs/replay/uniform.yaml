# Vanilla-ER: uniform sampling, no weights.
kind: uniform
capacity: 10_000
batch_size: 32
