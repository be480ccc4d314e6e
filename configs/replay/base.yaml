# The fields every replay scheme shares, set once. Each scheme (every other file in this folder)
# lists `base` first in its defaults and declares its components as `_target_` nodes
# that interpolate these fields (`${..alpha}`), so `replay.alpha=0.7` reaches every component that
# takes alpha. The schema is trainers/config.py:ReplayConfig; the trainer builds the nodes with
# hydra.utils.instantiate (trainers/build.py). Not a scheme itself: replay=base is refused.
name: ???                 # a label for run folders, sweeps and plots; nothing branches on it
capacity: 10_000          # transitions kept
batch_size: 32            # transitions per gradient step
alpha: 0.6                # priority exponent: P(i) ~ (|td_i| + eps)^alpha
beta: 0.4                 # importance exponent at the first gradient step ...
beta_end: 1.0             # ... annealed linearly to this at the last (when the sampler has a beta)
eps: 1e-6                 # priority offset. The one value a run uses: every sampler node takes
                          # ${..eps}. TorchRL's PrioritizedSampler and ImpPERSampler default to
                          # 1e-8 when built outside the trainer.
backend: local            # local | ray: the memory (storage, sampler, writer) in one Ray actor
tree: auto                # auto | torchrl | tensor. auto: PER's sum tree as torch tensors, drawn and
                          # written inside the compiled learner step, wherever the run allows it
                          # (trainers/build.py:tensor_tree_refusal); else TorchRL's C++ trees.
                          # torchrl: always the C++ trees. tensor: refused where it does not apply

# Schedule cadences, in gradient steps. Only the schemes whose schedule sweeps the memory read
# them (impper: K and D, oracle: R); they live here so that a preset (debug/smoke,
# experiment/paper_*) sets them once for every scheme of a sweep.
refit_every: 1_000        # K: steps between sweeps of the whole memory and sum-model refits
predict_every: 100        # D: steps between sum predictions
refresh_every: 10         # R: steps between full priority refreshes (1 = exact, O(memory) per step)
sweep_batch_size: 1024    # items per forward pass in a sweep
n_steps: 1                # n-step returns: TorchRL's MultiStepTransform on the buffer (1: none).
                          # The memory stores n-step transitions, so sweeps and the learner see
                          # the same targets (gamma^n bootstraps from steps_to_next_obs)

memory: frames            # frames | float. frames: image envs (env.kind=atari, minatar) keep each
                          # frame once as uint8 (torchrl_impper.FrameStorage, built by the trainer
                          # from the env kind; ~7.3 KB per Atari transition); float: the storage
                          # below for them too (float32 stacks, 226 KB per Atari transition)
storage:                  # every non-image env, and image envs with memory=float
  _target_: torchrl_impper.GatherStorage  # TorchRL's LazyTensorStorage, one gather a tensor on reads
  _partial_: true         # storage, sampler and writer are built by the buffer (here or in the Ray actor)
  max_size: ${..capacity}
  # not stored: bookkeeping no loss reads (RewardSum, StepCounter, InitTracker, the collector's
  # trajectory ids, DQN's Q-values); exclude=[] keeps every entry (api.md, GatherStorage)
  exclude: [episode_reward, step_count, is_init, collector, action_value, chosen_action_value]
