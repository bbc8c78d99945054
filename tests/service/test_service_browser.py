"""In a real browser (headless Chromium over the DevTools protocol), against a live server.

A real run is made by ``python -m sdfrecon`` (render task, tiny images); a PLY mesh is added to it
as an artifact of kind "mesh". Its page must load with no console errors and no request to any
other host, and the three.js viewer must draw the mesh (the canvas region of a screenshot is not
blank). Skips with the reason when Chromium or the npm front-end libraries are missing.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from sdfrecon.records import runs, scan
from service.app import vendor_available
from service.deps import Settings
from tests.service.svc_browser import Browser, find_chromium, region_stats
from tests.service.svc_helpers import REPO, LiveServer

CHROMIUM = find_chromium()
VENDOR = vendor_available(Settings(runs_dir=Path(".")))
pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="no chromium: `apt-get install chromium` "
                       "(scripts/setup_service.sh does it as root)"),
    pytest.mark.skipif(not all(VENDOR.values()), reason="front-end libraries missing: "
                       "run `bash scripts/setup_service.sh` (npm ci in web/)"),
]


@pytest.fixture(scope="module")
def real_run(tmp_path_factory) -> tuple[Path, str]:
    """A real render run (2 views of 48×48) with a torus mesh added as an artifact; (root, run id)."""
    root = tmp_path_factory.mktemp("real-runs")
    r = subprocess.run([sys.executable, "-m", "sdfrecon", "task=render", "scene=torus", "camera.n_views=2",
                        "camera.width=48", "camera.height=48", "progress=false", f"runs_dir={root}"],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = list(scan.scan_run_dirs(root))
    import pyvista as pv
    pv.ParametricTorus(ringradius=1.0, crosssectionradius=0.25).triangulate().save(str(run_dir / "mesh.ply"))
    rec = runs.RunRecord(run_dir, runs.read_record(run_dir))
    rec.add_artifact("mesh.ply", kind="mesh", description="torus surface")
    return root, runs.read_record(run_dir)["id"]


@pytest.fixture(scope="module")
def server(real_run, tmp_path_factory):
    srv = LiveServer(real_run[0], tmp_path_factory.mktemp("browser-cache") / "glb")
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    with Browser(CHROMIUM) as b:
        yield b


def only_local(urls: list[str], server: LiveServer) -> list[str]:
    """Return the requested URLs that went anywhere but this server (data:/blob: are local)."""
    bad = []
    for u in urls:
        p = urlsplit(u)
        if p.scheme in ("data", "blob", "about"):
            continue
        if p.scheme not in ("http", "https") or p.netloc != f"127.0.0.1:{server.port}":
            bad.append(u)
    return bad


def test_run_page_draws_the_mesh(server, real_run, browser, tmp_path):
    _, run_id = real_run
    browser.goto(f"{server.url}/runs/{run_id}")
    state = browser.wait_for("(() => { const v = document.getElementById('viewer');"
                             " return v && v.dataset.state !== 'loading' ? v.dataset.state : null })()", 60)
    assert state == "ready", browser.evaluate("document.querySelector('.viewer-msg').textContent")
    assert int(browser.evaluate("document.getElementById('viewer').dataset.triangles")) > 1000
    browser.wait_for("document.getElementById('metrics').dataset.state === 'ready'", 30)
    assert browser.evaluate("document.querySelectorAll('#metrics svg path').length") > 0  # curves plotted
    assert browser.evaluate("[...document.images].every(i => i.complete && i.naturalWidth > 0)")  # renders + GIF
    assert browser.evaluate("document.querySelectorAll('img[src$=\".gif\"]').length") == 1
    browser.evaluate("document.getElementById('viewer').scrollIntoView()")
    rect = browser.evaluate("(() => { const r = document.getElementById('viewer-canvas').getBoundingClientRect();"
                            " return [r.x, r.y, r.width, r.height] })()")
    png = browser.screenshot()
    (tmp_path / "run_page.png").write_bytes(png)
    stats = region_stats(png, rect)
    assert stats["std"] > 5 and stats["fraction_drawn"] > 0.01, stats  # not blank: the mesh is there
    assert browser.console_errors() == []
    assert only_local(browser.requested_urls(), server) == []


def test_viewer_mesh_is_the_converted_glb(server, real_run, browser):
    _, run_id = real_run
    urls = browser.requested_urls()
    assert any(u.endswith(f"/api/runs/{run_id}/meshes/mesh.glb") for u in urls)
    assert any("/vendor/three/build/three.module.js" in u for u in urls)


def test_viewer_shows_vertex_colours(server, real_run, browser, tmp_path):
    """A mesh with vertex colours (as task=fit_images writes it) is drawn in its colours: a red
    torus on the viewer's grey-blue background; the uncoloured one keeps the orange material."""
    import io

    import numpy as np
    import pyvista as pv
    from PIL import Image

    from sdfrecon.geometry.mesh import Mesh

    root, run_id = real_run
    (run_dir,) = list(scan.scan_run_dirs(root))
    poly = pv.ParametricTorus(ringradius=1.0, crosssectionradius=0.25).triangulate()
    v = np.asarray(poly.points, float)
    Mesh(v, poly.faces.reshape(-1, 4)[:, 1:].astype(np.int64),
         colors=np.tile(np.array([[200, 20, 20]], np.uint8), (len(v), 1))).save_ply(run_dir / "colored.ply")
    rec = runs.RunRecord(run_dir, runs.read_record(run_dir))
    rec.add_artifact("colored.ply", kind="mesh", description="red torus")

    def draw(name: str) -> tuple[str, np.ndarray]:
        browser.goto(f"{server.url}/runs/{run_id}")
        browser.wait_for("document.getElementById('viewer').dataset.state === 'ready'", 60)
        browser.evaluate(f"(() => {{ const s = document.getElementById('mesh-select');"
                         f" s.value = [...s.options].find(o => o.value.endsWith('/{name}.glb')).value;"
                         f" s.dispatchEvent(new Event('change')); }})()")
        browser.wait_for(f"(() => {{ const v = document.getElementById('viewer');"
                         f" return v.dataset.state === 'ready' && v.querySelector('.viewer-msg').textContent"
                         f".includes('vertices') && performance.getEntriesByType('resource')"
                         f".some(e => e.name.endsWith('/{name}.glb')) }})()", 60)
        browser.evaluate("document.getElementById('viewer').scrollIntoView()")
        browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
        rect = browser.evaluate("(() => { const r = document.getElementById('viewer-canvas').getBoundingClientRect();"
                                " return [r.x, r.y, r.width, r.height] })()")
        png = browser.screenshot()
        (tmp_path / f"{name}.png").write_bytes(png)
        x, y, w, h = (int(round(c)) for c in rect)
        crop = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float)[max(0, y):y + h, max(0, x):x + w]
        drawn = crop[np.abs(crop - crop[2, 2]).sum(-1) > 30]  # pixels unlike the background
        return browser.evaluate("document.getElementById('viewer').dataset.colored"), drawn

    colored, px = draw("colored")
    assert colored == "true" and len(px) > 1000
    r, g, b = np.median(px, axis=0)
    assert r > 2 * g and r > 2 * b, (r, g, b)  # red, not the orange material (high green)
    colored, px = draw("mesh")
    assert colored == "false" and len(px) > 1000
    r, g, b = np.median(px, axis=0)
    assert r > b and g > 1.5 * b, (r, g, b)  # the orange material
    assert browser.console_errors() == []


@pytest.mark.parametrize("page,ready", [
    ("/", None),
    ("/sweeps", None),
    ("/compare?run={run_id}", "document.getElementById('compare-plots').dataset.state === 'ready'"),
    ("/docs", "document.querySelectorAll('.opblock').length >= 10"),
])
def test_other_pages_load_cleanly(server, real_run, browser, page, ready):
    browser.goto(server.url + page.format(run_id=real_run[1]))
    if ready:
        browser.wait_for(ready, 60)
    assert browser.console_errors() == []
    assert only_local(browser.requested_urls(), server) == []


def test_sweep_page_plots(server, browser, tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep-runs")
    from tests.service.svc_helpers import write_run
    for job, eps in enumerate(["1e-4", "1e-5", "1e-6"]):
        write_run(root, f"sweeps/eps/20990101-000000-000000/{job}", overrides=[f"renderer.eps={eps}"],
                  sweep={"name": "eps", "job": job}, summary={"hit_rate": 0.1 * (job + 1)})
    srv = LiveServer(root, tmp_path_factory.mktemp("sweep-cache") / "glb")
    try:
        browser.goto(f"{srv.url}/sweeps/sweeps--eps--20990101-000000-000000")
        browser.wait_for("document.getElementById('sweep-plots').dataset.state === 'ready'", 30)
        assert browser.evaluate("document.querySelectorAll('#sweep-plots circle').length") == 3
        assert browser.console_errors() == []
    finally:
        srv.stop()


def test_sweep_parallel_coordinates_draw_brush_and_mark_the_best(server, browser, tmp_path_factory):
    """A 20-job sweep: one line per job through its parameters and headline metrics, drawn in
    under a second; brushing an axis dims the lines and table rows outside it; the best PSNR is bold."""
    root = tmp_path_factory.mktemp("parallel-runs")
    from tests.service.svc_helpers import write_run
    for job in range(20):
        beta = [0.005, 0.01, 0.05, 0.1, 0.5][job % 5]
        write_run(root, f"sweeps/beta/20990101-000000-000000/{job}", task="fit_images", scene="lego",
                  overrides=[f"model.density.beta={beta}", f"dataset.n_views={20 if job < 10 else 90}"],
                  sweep={"name": "beta", "job": job},
                  summary={"psnr": 20.0 + job * 0.3, "chamfer_l1_frac": 0.01 - job * 1e-4, "train_seconds": 600.0})
    srv = LiveServer(root, tmp_path_factory.mktemp("parallel-cache") / "glb")
    try:
        browser.goto(f"{srv.url}/sweeps/sweeps--beta--20990101-000000-000000")
        browser.wait_for("document.getElementById('sweep-parallel').dataset.state === 'ready'", 30)
        q = "document.querySelectorAll('#sweep-parallel path.job{}').length"
        assert browser.evaluate(q.format("")) == 20
        assert browser.evaluate("document.querySelectorAll('#sweep-parallel .axis').length") >= 4
        assert float(browser.evaluate("document.getElementById('sweep-parallel').dataset.ms")) <= 1000.0
        best = browser.evaluate("document.querySelector('#sweep-parallel path.job.best').dataset.job")
        assert best == "19" and browser.evaluate("document.querySelector('#sweep-table tr.best').dataset.job") == "19"
        browser.evaluate("window.SdfParallel.brush(0, -0.01, 0.3)")  # the lowest β values only
        dim = browser.evaluate(q.format(".dim"))
        assert 0 < dim < 20 and browser.evaluate("document.querySelectorAll('#sweep-table tr.dim').length") == dim
        browser.evaluate("window.SdfParallel.clear()")
        assert browser.evaluate(q.format(".dim")) == 0
        assert browser.console_errors() == []
    finally:
        srv.stop()


def test_sweep_best_job_in_the_browser_comes_from_the_most_reliable_configuration(server, browser, tmp_path_factory):
    """seeds=4, two configurations: ``flaky`` loses 2 of 4 fits to collapse and its survivors score
    highest. The plots and the parallel coordinates star steady's best job, not flaky's."""
    root = tmp_path_factory.mktemp("flaky-runs")
    from tests.service.svc_helpers import write_run
    runs_of = [("steady", 24.0 + 0.1 * s, "completed", False) for s in range(4)]
    runs_of += [("flaky", 27.0, "completed", False), ("flaky", 9.0, "failed", True),
                ("flaky", 27.4, "completed", False), ("flaky", 9.1, "completed", True)]
    for job, (dens, psnr, status, collapsed) in enumerate(runs_of):
        write_run(root, f"sweeps/flaky/20990101-000000-000000/{job}", task="fit_images", scene="lego", status=status,
                  overrides=[f"model/density={dens}", f"seed={job % 4}"], sweep={"name": "flaky", "job": job},
                  summary={"psnr": psnr, "train_seconds": 60.0, **({"collapsed": True} if collapsed else {})})
    srv = LiveServer(root, tmp_path_factory.mktemp("flaky-cache") / "glb")
    try:
        browser.goto(f"{srv.url}/sweeps/sweeps--flaky--20990101-000000-000000")
        browser.wait_for("document.getElementById('sweep-parallel').dataset.state === 'ready'"
                         " && document.getElementById('sweep-plots').dataset.state === 'ready'", 30)
        assert browser.evaluate("document.querySelector('#sweep-parallel path.job.best').dataset.job") == "3"
        assert browser.evaluate("document.querySelector('#sweep-table tr.best').dataset.job") == "3"
        assert browser.evaluate("document.getElementById('sweep-plots').dataset.best") == "3"
        assert "50% (2 of 4 completed)" in browser.evaluate("document.getElementById('sweep-seeds').textContent")
        assert browser.console_errors() == []
    finally:
        srv.stop()


def test_export_meshes_open_in_the_viewer_with_their_texture(browser, tmp_path_factory, tmp_path):
    """A run's export (task=export) is viewed from its row of the run page: its textured.glb,
    served as written, is drawn with its texture (a green one on an orange-shaded run mesh's
    page), and its mesh.ply through the GLB conversion."""
    import io

    import numpy as np
    import pyvista as pv
    import trimesh
    from PIL import Image

    from tests.service.svc_helpers import png_bytes, write_run

    root = tmp_path_factory.mktemp("export-runs")
    run_dir = write_run(root, "fit_images/torus/20990101-000000", task="fit_images",
                        artifacts=[{"path": "mesh.ply", "kind": "mesh"}])
    pv.ParametricTorus(ringradius=1.0, crosssectionradius=0.25).triangulate().save(str(run_dir / "mesh.ply"))
    sphere = trimesh.creation.icosphere(subdivisions=3)
    uv = np.c_[0.5 + 0.5 * sphere.vertices[:, 0], 0.5 + 0.5 * sphere.vertices[:, 1]]
    sphere.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.open(io.BytesIO(png_bytes((20, 190, 40), 32))))
    name = "20990101-010000"
    ex = write_run(root, f"fit_images/torus/20990101-000000/export/{name}", task="export",
                   summary={"resolution": 64, "faces": len(sphere.faces), "texture_size": 32},
                   artifacts=[{"path": "textured.glb", "kind": "textured_mesh"}, {"path": "mesh.ply", "kind": "mesh"}])
    (ex / "textured.glb").write_bytes(sphere.export(file_type="glb"))
    pv.Sphere().save(str(ex / "mesh.ply"))
    srv = LiveServer(root, tmp_path_factory.mktemp("export-cache") / "glb")
    try:
        browser.goto(f"{srv.url}/runs/fit_images--torus--20990101-000000")
        browser.wait_for("document.getElementById('viewer').dataset.state === 'ready'", 60)

        def view(suffix: str) -> np.ndarray:
            browser.evaluate(f"document.querySelector('button[data-view-mesh$=\"{suffix}\"]').click()")
            browser.wait_for(f"(() => {{ const v = document.getElementById('viewer');"
                             f" return v.dataset.state === 'ready' && performance.getEntriesByType('resource')"
                             f".some(e => e.name.endsWith('{suffix}')) }})()", 60)
            browser.evaluate("document.getElementById('viewer').scrollIntoView()")
            browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            rect = browser.evaluate("(() => { const r = document.getElementById('viewer-canvas')"
                                    ".getBoundingClientRect(); return [r.x, r.y, r.width, r.height] })()")
            png = browser.screenshot()
            (tmp_path / f"{suffix.replace('/', '_')}.png").write_bytes(png)
            x, y, w, h = (int(round(c)) for c in rect)
            crop = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float)[max(0, y):y + h, max(0, x):x + w]
            return crop[np.abs(crop - crop[2, 2]).sum(-1) > 30]  # pixels unlike the background

        px = view(f"/files/export/{name}/textured.glb")
        assert browser.evaluate("document.getElementById('viewer').dataset.textured") == "true"
        assert browser.evaluate("document.getElementById('mesh-select').value").endswith("textured.glb")
        r, g, b = np.median(px, axis=0)
        assert len(px) > 1000 and g > 1.5 * r and g > 1.5 * b, (r, g, b)  # green: the texture, not orange
        px = view(f"/meshes/export--{name}--mesh.glb")
        assert browser.evaluate("document.getElementById('viewer').dataset.textured") == "false"
        r, g, b = np.median(px, axis=0)
        assert len(px) > 1000 and r > b and g > 1.5 * b, (r, g, b)  # the orange material
        assert browser.console_errors() == []
    finally:
        srv.stop()
