name: Humanoid-v5
kind: mujoco
solved_return: null     # eval.stop_return's default: gymnasium gives no reward_threshold
eval_max_steps: 1_000   # eval.max_steps's default: gymnasium's time limit
