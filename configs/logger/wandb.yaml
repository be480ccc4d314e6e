backend: wandb         # pip install wandb
project: torchrl-impper
