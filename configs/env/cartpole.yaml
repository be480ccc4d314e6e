name: CartPole-v1
kind: classic
