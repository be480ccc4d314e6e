backend: tensorboard   # pip install tensorboard
