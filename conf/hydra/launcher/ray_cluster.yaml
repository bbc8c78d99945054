# Sweep jobs on an existing Ray cluster (hydra-ray-launcher), found by address: RAY_ADDRESS or
# hydra.launcher.ray.init.address (e.g. ray://head:10001 through Ray Client, or auto on a node of
# the cluster). The workers need sdfrecon installed from the same requirements.lock, and the
# dataset paths (dataset.root) and runs_dir must be reachable from them (a shared file system), as
# each job reads its data and writes its run record where it runs. Both are checked: relative paths
# are made absolute in the driver (its working directory, else its checkout), and each job, before
# it trains, fails (recorded, one error: line naming key, path and node) when its data is not on its
# node, and compares its node's environment with the driver's (env_check below; sdfrecon/launch/cluster.py).
#   RAY_ADDRESS=ray://head:10001 python -m sdfrecon +sweep=beta hydra/launcher=ray_cluster
# A job whose node (or worker process) dies is retried from its start on another node up to
# ray.remote.max_retries times; then the driver records it failed ("Ray lost the job: NodeDiedError
# ..."), the other jobs run on, and the sweep exits non-zero naming it (sdfrecon/launch/ray_launcher.py).
defaults:
  - sdfrecon_ray     # hydra-ray-launcher's schema plus env_check (hydra_plugins/sdfrecon_launcher/)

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

# a node whose environment differs from the driver's (requirements.lock sha256, Python, torch,
# sdfrecon commit): error fails its jobs before they train, each recorded failed naming the node and
# what differs; warn runs them, named on stderr and in run.json (config.cluster.env_differences);
# off compares nothing (the node's fingerprint is recorded all the same). A node whose lock file is
# not the checkout's requirements.lock names it in SDFRECON_REQUIREMENTS_LOCK.
env_check: error
