name: Reacher-v5
kind: mujoco
