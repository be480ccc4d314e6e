name: CartPole-v1
kind: classic
solved_return: 475      # eval.stop_return's default: gymnasium's reward_threshold
eval_max_steps: 500     # eval.max_steps's default: gymnasium's time limit
