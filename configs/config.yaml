# impper-train: the primary config. Defaults reproduce "Imp-PER Double-DQN solves CartPole-v1".
defaults:
  - train_schema
  - _self_
  - algo: dqn
  - env: cartpole
  - replay: impper
  - optional experiment: null
  - optional debug: null

# Every run-level default lives here (trainers/config.py's schemas hold the types, no values).
seed: 0
device: cpu              # networks and learner batches; the sum-trees stay on the CPU
num_threads: 1           # torch threads (two made small-network runs slower here)
resume: false            # continue from the newest checkpoint in the run folder (docs/training.md)
progress: true           # tqdm progress bar

compile:                   # TorchRL's sota-implementations keys and default (trainers/update.py)
  compile: true            # torch.compile the learner's step, Adam included (trainers/fused_step.py), and DDPG's act; the
                           # first steps compile, and the run says how long in one line (docs/training.md).
                           # false: eager (debugging; the presets of short runs)
  compile_mode: null       # torch.compile's mode (null: its default)
  guards: all              # all: dynamo's guards; tensors: its tensor guards and the step's own check of
                           # what it read from Python (faster calls; trainers/traced_values.py)

collector:
  total_frames: 60_000     # env steps
  frames_per_batch: 10     # env steps per collector batch
  init_random_frames: 1_000
  updates_per_batch: 10    # gradient steps per batch: one per env step
  backend: local           # local | ray: TorchRL's RayCollector over num_workers actors
  num_workers: 1           # ray: collector actors; frames_per_batch is split evenly among them
  num_envs: 1              # local: environments stepped together (gymnasium's vector env); batches
                           # are [num_envs, frames_per_batch / num_envs], stored time-major
  kind: auto               # local: auto (FrameCollector wherever the run allows it: one classic or
                           # MuJoCo env; else TorchRL's Collector) | torchrl | frames (refused where
                           # it does not apply): docs/training.md

eval:
  every_frames: 5_000
  episodes: 5
  max_steps: ${env.eval_max_steps}     # the env group's: its time limit (CartPole-v1: 500)
  stop_return: ${env.solved_return}    # the env group's solved score (CartPole-v1: 475): stop there
                                       # (null: train to the end)
  env_seed_offset: 1       # the evaluation env is built with seed + 1, apart from the training env's seed
  reseed_stride: 1_000     # evaluation k = 1, 2, ... reseeds it with seed + 1000 k: a score does not
                           # depend on how many evaluations ran before

logger:
  backend: csv             # csv | tensorboard | wandb | mlflow (a field: TorchRL's ConfigStore owns logger/csv)
  every_frames: 1_000
  project: torchrl-impper   # wandb / mlflow project

checkpoint:
  every_frames: 20_000
  keep_last: 2
  trust_pickle: false      # resume=true refuses a checkpoint file that holds pickled objects (docs/training.md)

ray:                       # collector.backend=ray / replay.backend=ray (docs/distributed.md)
  address: null            # null: a private Ray on this machine (loopback); auto | ray://host:port
  num_cpus: null           # the private instance's CPUs (null: all cores)
  worker_cpus: 1.0         # CPUs Ray reserves per collector worker
  buffer_cpus: 0.0         # CPUs Ray reserves for the replay actor
  log_to_driver: true      # print the workers' output in the learner's

hydra:
  run:
    # env.name's "/" (ALE/Pong-v5, MinAtar/Breakout-v0) becomes "-": one folder per run
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${algo.name}_${impper.path_part:${env.name}}_${replay.name}_s${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${replay.name}_s${seed}
  job:
    chdir: false
  help:
    app_name: impper-train
    footer: |-
      replay=base is the fields the replay schemes share, not a scheme. Continue a stopped run with
      impper-train hydra.run.dir=<run folder> resume=true (docs/training.md). Powered by Hydra
      (https://hydra.cc); use --hydra-help to view Hydra specific help.
