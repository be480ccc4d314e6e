name: ALE/Bowling-v5   # with frameskip=1, sticky actions off; frame_skip below
kind: atari
frame_skip: 4
noop_max: 30
