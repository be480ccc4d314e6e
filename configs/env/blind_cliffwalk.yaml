# The Blind Cliffwalk (Schaul et al. 2016, "Prioritized Experience Replay", section 3.1, Fig. 1,
# appendix B.1): n states, the right action alternates from state to state, the wrong one ends
# the episode, reward 1 at the end of the chain (envs/cliffwalk.py). Linear Q on the one-hot state
# (envs/networks.py:linear_q_network). The paper discounts with gamma = 1 - 1/n (algo.gamma=0.9 at
# n = 10) and learns from a memory of every transition (envs.blind_cliffwalk_memory), not online.
name: torchrl_impper/BlindCliffwalk-v0
kind: cliffwalk
n: 10                     # states in the chain (paper: 2 to 16)
solved_return: null     # eval.stop_return's default: no solved score
eval_max_steps: 500     # eval.max_steps's default: episodes end within n steps
