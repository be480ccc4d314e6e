name: InvertedPendulum-v5
kind: mujoco
