# Sweep jobs on a Ray instance started on this machine for the sweep (hydra-ray-launcher).
#   python -m sdfrecon +sweep=beta hydra/launcher=ray_local
defaults:
  - sdfrecon_ray     # hydra-ray-launcher's schema plus env_check (hydra_plugins/sdfrecon_launcher/)

_target_: hydra_plugins.sdfrecon_launcher.ray_launcher.RayLauncher   # waits for every job; a lost one is recorded failed

ray:
  init:
    address: null             # null: start a local instance (and stop it when the sweep ends)
    num_cpus: null            # CPUs Ray may use (null: all of them)
    include_dashboard: false
  remote:
    num_cpus: 1               # CPUs reserved per job; threads=auto gives the job as many torch threads
    max_retries: 0            # a worker that dies here (the OOM killer, a crash) would die again

env_check: warn               # the workers are this machine's: a difference is named, never fatal
