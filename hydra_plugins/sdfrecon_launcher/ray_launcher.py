"""The launcher of ``hydra/launcher=ray_local`` and ``ray_cluster``: hydra-ray-launcher's, waiting
for every job and recording the ones Ray lost with their node, and checking each job's node against
the driver — its environment, its data paths (:mod:`sdfrecon.launch.ray_launcher`, :mod:`sdfrecon.launch.cluster`).

Defined here because Hydra accepts launcher classes from the ``hydra_plugins`` namespace only;
Ray is imported when a sweep launches, not when Hydra scans its plugins at every start. The config
schema (``sdfrecon_ray``: hydra-ray-launcher's ``ray`` plus ``env_check``) is registered here too,
as the scan imports this module before any config is composed."""
# no `from __future__ import annotations`: Hydra's plugin scan runs this module before it is in
# sys.modules, where dataclasses would look its string annotations up
from dataclasses import dataclass
from typing import Sequence

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn
from hydra_plugins.hydra_ray_launcher._config import RayLauncherConf
from hydra_plugins.hydra_ray_launcher.ray_launcher import RayLauncher as PluginRayLauncher
from omegaconf import DictConfig


@dataclass
class SdfreconRayLauncherConf(RayLauncherConf):
    """hydra-ray-launcher's config (``ray.init``, ``ray.remote``) and what a job does when its
    node's environment differs from the driver's: ``error`` (the job fails, recorded), ``warn``
    (it runs, the difference named on stderr and in its record) or ``off``."""

    _target_: str = "hydra_plugins.sdfrecon_launcher.ray_launcher.RayLauncher"
    env_check: str = "error"


ConfigStore.instance().store(group="hydra/launcher", name="sdfrecon_ray", node=SdfreconRayLauncherConf,
                             provider="sdfrecon")


class RayLauncher(PluginRayLauncher):
    """hydra-ray-launcher's ``RayLauncher`` (same ``ray.init`` / ``ray.remote`` config) whose jobs
    outlive a lost node and are checked on theirs: see :func:`sdfrecon.launch.ray_launcher.launch`."""

    def __init__(self, ray: DictConfig, env_check: str = "error") -> None:
        super().__init__(ray=ray)
        self.env_check = env_check

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from sdfrecon.launch.ray_launcher import launch

        return launch(self, job_overrides, initial_job_idx)
