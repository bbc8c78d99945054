"""Shared fixtures: repository paths, scene configs from ``conf/scene/*.yaml``, small cameras.

Everything here is CPU-only and small (images of at most 64×64) so the suite stays fast.
"""
from __future__ import annotations

import copy
import os
import sys
from pathlib import Path
from typing import Callable

import pytest
import torch
import yaml

REPO_ROOT = Path(__file__).resolve().parent.parent
CONF_DIR = REPO_ROOT / "conf"

if str(REPO_ROOT) not in sys.path:  # import sdfrecon from the checkout, wherever pytest runs
    sys.path.insert(0, str(REPO_ROOT))

from sdfrecon.config.schemas import register_resolvers  # noqa: E402
from sdfrecon.geometry.camera import Camera  # noqa: E402
from sdfrecon.geometry.poses import look_at, orbit_poses  # noqa: E402
from sdfrecon.scenes.build import build_scene  # noqa: E402
from sdfrecon.scenes.scene import Scene  # noqa: E402

# the configs' schemas and resolvers, as the CLI registers them: a test module that composes
# configs must not depend on another having registered them first
register_resolvers()

# The tensors here are small (≤ 64×64 rays): extra intra-op threads bring nothing, and on a busy
# 2-core machine they oversubscribe the CPU and slow every kernel down by ~50×. One thread keeps
# the suite's run time predictable; results do not depend on it.
torch.set_num_threads(1)
# and the same for the command lines the tests start: with one test process per core (make test:
# pytest -n auto), a child with a thread per core would oversubscribe the machine
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

_SCENE_CACHE: dict[str, dict] = {}


def load_scene_yaml(name: str) -> dict:
    """Return a fresh copy of ``conf/scene/<name>.yaml`` as plain Python (yaml.safe_load)."""
    if name not in _SCENE_CACHE:
        with open(CONF_DIR / "scene" / f"{name}.yaml", encoding="utf-8") as f:
            _SCENE_CACHE[name] = yaml.safe_load(f)
            _SCENE_CACHE[name].pop("defaults", None)  # the schema (Hydra's defaults list), not a scene key
    return copy.deepcopy(_SCENE_CACHE[name])


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (holds ``sdfrecon/`` and ``conf/``)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def conf_dir() -> Path:
    """The Hydra config directory ``conf/``."""
    return CONF_DIR


@pytest.fixture(scope="session")
def scene_yaml() -> Callable[[str], dict]:
    """A loader: ``scene_yaml("torus")`` → a fresh dict of ``conf/scene/torus.yaml``."""
    return load_scene_yaml


@pytest.fixture(scope="session")
def torus_scene() -> Scene:
    """The reference torus (R = 1, r = 0.25, ring in the xy-plane) from ``conf/scene/torus.yaml``."""
    return build_scene(load_scene_yaml("torus"))


@pytest.fixture(scope="session")
def complex_scene() -> Scene:
    """The 158-primitive scene of ``conf/scene/complex.yaml`` (its culling grid is built lazily)."""
    return build_scene(load_scene_yaml("complex"))


@pytest.fixture
def small_camera() -> Camera:
    """A 48×48 camera at (3, 0, 1.5) looking at the origin with z up (60° horizontal FOV)."""
    return Camera.from_fov(48, 48, 60.0, look_at((3.0, 0.0, 1.5), (0.0, 0.0, 0.0), "z"))


@pytest.fixture(scope="session")
def orbit_cameras() -> Callable[..., list[Camera]]:
    """A factory of orbit cameras: ``orbit_cameras(n, radius, size=64, fov=60, elevation=30)``."""

    def make(n: int, radius: float, size: int = 64, fov: float = 60.0, elevation: float = 30.0,
             start_azimuth: float = 0.0) -> list[Camera]:
        poses = orbit_poses(n, radius, elevation, "z", start_azimuth_deg=start_azimuth)
        return [Camera.from_fov(size, size, fov, p) for p in poses]

    return make


@pytest.fixture(autouse=True)
def _deterministic() -> None:
    """Seed torch before every test so random points are reproducible."""
    torch.manual_seed(0)


# Hypothesis profiles for the property tests (tests/**/test_*_properties.py), chosen by the
# environment variable HYPOTHESIS_PROFILE: "default" keeps the normal run fast (all of them in
# ~10 s); "stress" tries 20× more examples for a long numerical-stability run and prints a
# reproduction blob for every failure. Tests that pass their own max_examples keep it under both.
import os  # noqa: E402

from hypothesis import settings as _hyp_settings  # noqa: E402

_hyp_settings.register_profile("default", deadline=None, max_examples=50)
_hyp_settings.register_profile("stress", deadline=None, max_examples=1000, print_blob=True)
_hyp_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
