name: MountainCar-v0
kind: classic
solved_return: -110     # eval.stop_return's default: gymnasium's reward_threshold
eval_max_steps: 200     # eval.max_steps's default: gymnasium's time limit
