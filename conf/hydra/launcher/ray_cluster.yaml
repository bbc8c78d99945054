# Sweep jobs on an existing Ray cluster (hydra-ray-launcher), found by address: RAY_ADDRESS or
# hydra.launcher.ray.init.address (e.g. ray://head:10001 through Ray Client, or auto on a node of
# the cluster). The workers need sdfrecon installed from the same requirements.lock, and the
# dataset paths (dataset.root) and runs_dir must be reachable from them (a shared file system), as
# each job reads its data and writes its run record where it runs.
#   RAY_ADDRESS=ray://head:10001 python -m sdfrecon +sweep=beta hydra/launcher=ray_cluster
# A job whose node (or worker process) dies is retried from its start on another node up to
# ray.remote.max_retries times; then the driver records it failed ("Ray lost the job: NodeDiedError
# ..."), the other jobs run on, and the sweep exits non-zero naming it (sdfrecon/ray_launcher.py).
defaults:
  - ray

_target_: hydra_plugins.sdfrecon_launcher.ray_launcher.RayLauncher   # the plugin's launcher, surviving a lost node

ray:
  init:
    address: ${oc.env:RAY_ADDRESS,auto}
    # present and null, so the launcher's local-instance default (75 MB) is not passed: Ray refuses
    # object_store_memory when joining an existing cluster
    object_store_memory: null
  remote:
    num_cpus: 4               # CPUs reserved per job (threads=auto gives it that many torch threads)
    max_retries: 1            # reruns of a job whose node or worker died (never for a job that raised)
