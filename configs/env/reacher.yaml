name: Reacher-v5
kind: mujoco
solved_return: -3.75    # eval.stop_return's default: gymnasium's reward_threshold
eval_max_steps: 50      # eval.max_steps's default: gymnasium's time limit
