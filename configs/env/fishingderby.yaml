name: ALE/FishingDerby-v5   # with frameskip=1, sticky actions off; frame_skip below
kind: atari
frame_skip: 4
noop_max: 30
solved_return: null     # eval.stop_return's default: no solved score
eval_max_steps: 27_000  # eval.max_steps's default: 108k frames at frame skip 4 (the usual cap)
