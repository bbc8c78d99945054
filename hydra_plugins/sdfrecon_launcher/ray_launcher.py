"""The launcher of ``hydra/launcher=ray_local`` and ``ray_cluster``: hydra-ray-launcher's, waiting
for every job and recording the ones Ray lost with their node (:mod:`sdfrecon.ray_launcher`).

Defined here because Hydra accepts launcher classes from the ``hydra_plugins`` namespace only;
Ray is imported when a sweep launches, not when Hydra scans its plugins at every start."""
from __future__ import annotations

from typing import Sequence

from hydra.core.utils import JobReturn
from hydra_plugins.hydra_ray_launcher.ray_launcher import RayLauncher as PluginRayLauncher


class RayLauncher(PluginRayLauncher):
    """hydra-ray-launcher's ``RayLauncher`` (same ``ray.init`` / ``ray.remote`` config) whose jobs
    outlive a lost node: see :func:`sdfrecon.ray_launcher.launch`."""

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from sdfrecon.ray_launcher import launch

        return launch(self, job_overrides, initial_job_idx)
