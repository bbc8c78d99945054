"""Fixtures of the results-service tests: synthetic runs directories, a test client, a live server."""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest

from tests.service.svc_helpers import SECRET, LiveServer, build_tree, make_client


@pytest.fixture(scope="session")
def sphere_ply(tmp_path_factory) -> Path:
    """A triangulated sphere saved as PLY by pyvista."""
    import pyvista as pv
    path = tmp_path_factory.mktemp("meshes") / "sphere.ply"
    pv.Sphere(theta_resolution=24, phi_resolution=24).save(str(path))
    return path


@pytest.fixture(scope="session")
def outside_dir(tmp_path_factory) -> Path:
    """A directory outside every runs directory, holding a secret the service must never serve."""
    d = tmp_path_factory.mktemp("outside")
    (d / "secret.png").write_bytes(SECRET)
    (d / "secret.txt").write_bytes(SECRET)
    return d


@pytest.fixture(scope="session")
def runs_tree(tmp_path_factory, sphere_ply, outside_dir) -> Path:
    """A shared, read-only runs directory (tests that change runs make their own)."""
    return build_tree(tmp_path_factory.mktemp("runs"), sphere_ply, outside_dir)


@pytest.fixture()
def fresh_tree(tmp_path, sphere_ply, outside_dir) -> Path:
    """A runs directory of this test's own (it may change it)."""
    return build_tree(tmp_path / "runs", sphere_ply, outside_dir)


@pytest.fixture(scope="session")
def client(runs_tree, tmp_path_factory):
    """A TestClient over the shared runs directory."""
    with make_client(runs_tree, tmp_path_factory.mktemp("glb-cache")) as c:
        yield c


@pytest.fixture(scope="session")
def live_server(runs_tree, tmp_path_factory) -> Iterator[LiveServer]:
    """A live server over the shared runs directory."""
    srv = LiveServer(runs_tree, tmp_path_factory.mktemp("live-cache") / "glb")
    try:
        yield srv
    finally:
        srv.stop()
