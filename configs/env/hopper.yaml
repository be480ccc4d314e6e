name: Hopper-v5
kind: mujoco
