name: InvertedDoublePendulum-v5
kind: mujoco
