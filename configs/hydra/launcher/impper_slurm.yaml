# Runs of a sweep as SLURM jobs: Hydra's submitit launcher (hydra-submitit-launcher, in the
# distributed extra), one job array, one run per job. Sized for one CPU run of the paper's
# Atari grid (1.5e7 frames); set partition/account for your cluster on the command line:
#   impper-train -m experiment=paper_atari_grid hydra/launcher=impper_slurm hydra.launcher.partition=<p>
# A job killed at its time limit gets SIGTERM, writes a checkpoint and exits; resubmit the run
# with hydra.run.dir=<its folder> resume=true.
defaults:
  - submitit_slurm

timeout_min: 4320         # 3 days per run
cpus_per_task: 4          # env stepping + learner; device=cuda needs gpus_per_node=1 as well
gpus_per_node: null
mem_gb: 16                # a 1e6-transition Atari frame memory: 8.4 GB RSS full, 10.4 GB at a sweep's peak
                          # (measured, docs/distributed.md), plus headroom; replay.memory=float needs ~230 GB
tasks_per_node: 1
nodes: 1
array_parallelism: 50     # runs in flight at once
