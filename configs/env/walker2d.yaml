name: Walker2d-v5
kind: mujoco
