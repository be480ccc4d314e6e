name: Humanoid-v5
kind: mujoco
