name: Acrobot-v1
kind: classic
