name: Hopper-v5
kind: mujoco
solved_return: 3800     # eval.stop_return's default: gymnasium's reward_threshold
eval_max_steps: 1_000   # eval.max_steps's default: gymnasium's time limit
