# Runs of a sweep in parallel on one machine: Hydra's joblib launcher (hydra-joblib-launcher,
# a core dependency), one run per process. Each run uses num_threads torch threads (default 1),
# so n_jobs = cores is the useful ceiling; 2 on this project's 2-core machine.
#   impper-train -m hydra/launcher=impper_joblib replay=uniform,per,impper seed=0,1,2
defaults:
  - joblib

n_jobs: 2                 # runs at once
backend: loky             # separate processes (threads would share one GIL)
prefer: processes
