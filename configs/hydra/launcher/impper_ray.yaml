# Runs of a sweep as tasks on a running Ray cluster: Hydra's Ray launcher
# (hydra-ray-launcher==1.2.2, NOT in the distributed extra: it requires cloudpickle<3 and would
# downgrade the cloudpickle 3 that torchrl, tensordict and gymnasium are installed with; install
# it yourself in the cluster's environment: pip install hydra-ray-launcher==1.2.2).
# This preset is self-contained (it does not extend the plugin's `ray` config) so it composes
# without the plugin; the plugin is needed to launch.
#   ray start --head   # or an existing cluster: ray.init.address below
#   impper-train -m hydra/launcher=impper_ray replay=uniform,per,impper seed=0,1,2,3,4
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: auto         # join the running cluster (null: start a local one)
  remote:
    num_cpus: 2           # CPUs per run (a Ray task)
