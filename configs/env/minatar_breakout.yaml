# MinAtar Breakout (Young & Tian 2019, arXiv:1903.03176; PyPI minatar==1.0.15): -v0 is the full
# action set of 6 actions, as in the paper (-v1: the game's minimal set). The package's defaults
# are the paper's: sticky actions with probability 0.1, difficulty ramping on; no time limit.
# Q-network: envs/networks.py:minatar_q_network. DQN settings: experiment=minatar_small.
name: MinAtar/Breakout-v0
kind: minatar
solved_return: null     # eval.stop_return's default: no solved score
eval_max_steps: 5_000   # eval.max_steps's default: as experiment=minatar_small
