name: MountainCar-v0
kind: classic
