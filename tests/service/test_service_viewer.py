"""The mesh viewer in headless Chromium: display modes, the mesh coloured by its distance to the
ground truth (per-vertex error written by sdfrecon.evaluation.mesh_error, as the fit tasks do), the colour
bar, the ground-truth overlay, keyboard use, and synchronised viewers on the compare page.

The meshes are real: a torus (ring radius 1, tube 0.25) scored against the exact SDF of a torus
of ring radius 1.06, so the error runs from 0.007 (top and bottom of the tube) to 0.06 (its
equators).
Screenshots are checked by their pixels. Skips with the reason when Chromium or the npm
front-end libraries are missing.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from sdfrecon.records import runs
from sdfrecon.evaluation.mesh_error import GroundTruth, write_mesh_error
from sdfrecon.geometry.mesh import Mesh
from service.app import vendor_available
from service.deps import Settings
from tests.service.svc_browser import Browser, find_chromium
from tests.service.svc_helpers import LiveServer, write_run

CHROMIUM = find_chromium()
pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="no chromium: `apt-get install chromium` "
                       "(scripts/setup_service.sh does it as root)"),
    pytest.mark.skipif(not all(vendor_available(Settings(runs_dir=Path("."))).values()),
                       reason="front-end libraries missing: run `bash scripts/setup_service.sh` (npm ci in web/)"),
]


def torus(ring: float = 1.0, tube: float = 0.25) -> Mesh:
    import pyvista as pv
    p = pv.ParametricTorus(ringradius=ring, crosssectionradius=tube, u_res=96, v_res=48).triangulate().clean()
    return Mesh(np.asarray(p.points, float), p.faces.reshape(-1, 4)[:, 1:].astype(np.int64))


def torus_sdf(ring: float, tube: float = 0.25):
    def f(x: np.ndarray) -> np.ndarray:
        q = np.stack([np.hypot(x[:, 0], x[:, 1]) - ring, x[:, 2]], 1)
        return np.linalg.norm(q, axis=1) - tube
    return f


def fitted_run(root: Path, rel: str, ring_gt: float | None, psnr: float = 25.0, chamfer: float = 0.01) -> str:
    """A fit_points-like run with mesh.ply and, when ``ring_gt``, its error and ground truth."""
    d = write_run(root, rel, task="fit_points", scene=None,
                  summary={"chamfer_l1_frac": chamfer, "fscore": 0.9, "psnr": psnr},
                  metrics=[{"step": s, "kind": "eval", "train_seconds": 2.0 * s, "psnr": psnr - 5 + s}
                           for s in range(1, 6)])
    rec = runs.RunRecord(d, runs.read_record(d))
    m = torus()
    m.save_ply(d / "mesh.ply")
    rec.add_artifact("mesh.ply", "mesh")
    if ring_gt is not None:
        gt = GroundTruth(sdf=torus_sdf(ring_gt), points=torus(ring_gt).vertices)
        write_mesh_error(rec, m, gt, diagonal=float(np.linalg.norm([2 * 1.31, 2 * 1.31, 0.5])))
    return runs.read_record(d)["id"]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("viewer-runs")
    ids = {"gt": fitted_run(root, "fit_points/torus/a", 1.06, 25.0, 0.012),
           "gt2": fitted_run(root, "fit_points/torus/b", 1.03, 27.0, 0.008),
           "plain": fitted_run(root, "fit_points/torus/c", None)}
    for job in range(6):  # a small sweep for the sweep page
        write_run(root, f"sweeps/beta/20990101-000000-000000/{job}", task="fit_images", scene="torus",
                  overrides=[f"model.density.beta={[0.01, 0.05, 0.1][job % 3]}", f"dataset.n_views={20 if job < 3 else 'all'}"],
                  sweep={"name": "beta", "job": job},
                  summary={"psnr": 20.0 + job, "chamfer_l1_frac": 0.02 - job * 1e-3, "train_seconds": 60.0 + job})
    srv = LiveServer(root, tmp_path_factory.mktemp("viewer-cache") / "glb")
    srv.root = root
    yield srv, ids
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    with Browser(CHROMIUM) as b:
        b.send("Emulation.setDeviceMetricsOverride", width=1400, height=900, deviceScaleFactor=1, mobile=False)
        yield b


def srv_dir(srv: LiveServer) -> Path:
    return srv.root  # type: ignore[attr-defined]


def frames(b: Browser, n: int = 3) -> None:
    b.evaluate(f"new Promise(r => {{ let k = {n}; const f = () => --k ? requestAnimationFrame(f) : r(); requestAnimationFrame(f); }})")


def viewer_pixels(b: Browser, sel: str = "#viewer-canvas") -> np.ndarray:
    """The viewer's canvas region of a screenshot, (H, W, 3) float RGB."""
    from PIL import Image
    frames(b)
    x, y, w, h = (int(round(v)) for v in b.evaluate(
        f"(() => {{ const r = document.querySelector('{sel}').getBoundingClientRect(); return [r.x, r.y, r.width, r.height] }})()"))
    img = np.asarray(Image.open(io.BytesIO(b.screenshot())).convert("RGB")).astype(float)
    return img[max(0, y):y + h, max(0, x):x + w]


def drawn(px: np.ndarray) -> np.ndarray:
    """The pixels unlike the viewer's background (its top-left corner), (K, 3)."""
    return px[np.abs(px - px[2, 2]).sum(-1) > 40]


def set_mode(b: Browser, mode: str) -> None:
    b.evaluate(f"document.querySelector('#viewer-tools input[value={mode}]').click()")
    b.wait_for(f"document.getElementById('viewer').dataset.mode === '{mode}'", 10)


def open_run(b: Browser, srv: LiveServer, run_id: str) -> None:
    b.goto(f"{srv.url}/runs/{run_id}")
    b.wait_for("(() => { const v = document.getElementById('viewer');"
               " return v.dataset.state === 'ready' && v.dataset.errorState !== 'loading' })()", 60)


def test_error_colours_colour_bar_and_modes(site, browser):
    srv, ids = site
    open_run(browser, srv, ids["gt"])
    v = "document.getElementById('viewer').dataset"
    assert browser.evaluate(f"{v}.errorState") == "ready"
    px = drawn(viewer_pixels(browser))
    assert len(px) > 5000
    r, g, b = np.median(px, axis=0)
    assert r > b and g > 1.5 * b, (r, g, b)  # shaded: the orange material
    set_mode(browser, "error")
    px = drawn(viewer_pixels(browser))
    low = ((px[:, 2] > px[:, 0] + 30) & (px[:, 2] > 60)).mean()  # viridis' purple / blue / teal end
    high = ((px[:, 0] > 120) & (px[:, 1] > 150) & (px[:, 2] < 110)).mean()  # its green-yellow end
    assert low > 0.1 and high > 0.05, (low, high)
    bar = browser.evaluate("(() => { const c = document.querySelector('#viewer .colorbar');"
                           " return c && !c.hidden ? c.textContent : null })()")
    assert bar and "% of the diagonal" in bar and "exact surface" in bar, bar
    # the auto scale tops at the 95th percentile (≈ 0.06 / 3.74 = 1.6 % here), as the record says
    p95 = runs.read_record(srv_dir(srv) / "fit_points/torus/a")["summary"]["vertex_error"]["p95"]
    assert f"≥ {100 * p95:.2g} %" in bar, (bar, p95)
    browser.evaluate("(() => { const s = document.getElementById('viewer-tools-scale'); s.value = '1';"
                     " s.dispatchEvent(new Event('change')); })()")
    px1 = drawn(viewer_pixels(browser))
    high1 = ((px1[:, 0] > 120) & (px1[:, 1] > 150) & (px1[:, 2] < 110)).mean()
    assert high1 > high + 0.1, (high, high1)  # a 1 % scale saturates much more of the torus
    set_mode(browser, "normals")
    px = drawn(viewer_pixels(browser))
    assert px.std(axis=0).mean() > 25  # normal colours vary over the surface
    set_mode(browser, "wireframe")
    px = viewer_pixels(browser)
    lum = px @ np.array([0.299, 0.587, 0.114])
    assert (lum < 120).mean() > 0.01  # the dark edges over a light fill
    check_a11y(browser)
    assert browser.console_errors() == []


def test_ground_truth_overlay_toggles(site, browser):
    srv, ids = site
    open_run(browser, srv, ids["gt"])
    browser.wait_for("document.getElementById('viewer').dataset.gtState === 'ready'", 60)
    before = viewer_pixels(browser)
    browser.evaluate("document.getElementById('viewer-tools-gt').click()")
    after = viewer_pixels(browser)
    changed = (np.abs(after - before).sum(-1) > 30).mean()
    assert changed > 0.01, changed  # the translucent blue ground truth over the torus
    where = np.abs(after - before).sum(-1) > 30
    blueness = lambda img: np.median(img[where][:, 2] - img[where][:, 0])  # noqa: E731
    assert blueness(after) > blueness(before) + 20  # bluer where it changed
    browser.evaluate("document.getElementById('viewer-tools-gt').click()")
    back = viewer_pixels(browser)
    assert (np.abs(back - before).sum(-1) > 30).mean() < 0.2 * changed
    assert browser.console_errors() == []


def test_without_ground_truth_the_error_controls_are_disabled(site, browser):
    srv, ids = site
    open_run(browser, srv, ids["plain"])
    assert browser.evaluate("document.getElementById('viewer').dataset.errorState") == "none"
    assert browser.evaluate("document.querySelector('#viewer-tools input[value=error]').disabled")
    assert browser.evaluate("document.getElementById('viewer-tools-gt').disabled")
    assert browser.console_errors() == []


def test_the_focused_viewer_orbits_with_the_keyboard(site, browser):
    srv, ids = site
    open_run(browser, srv, ids["gt"])
    browser.evaluate("document.getElementById('viewer-canvas').focus()")
    cam = "SdfViewers[0].camera.position.toArray().map(v => +v.toFixed(4))"
    p0 = browser.evaluate(cam)
    for _ in range(5):  # shift + ←: orbit (OrbitControls' keys)
        browser.send("Input.dispatchKeyEvent", type="keyDown", key="ArrowLeft", code="ArrowLeft",
                     windowsVirtualKeyCode=37, modifiers=8)
    frames(browser, 10)
    assert browser.evaluate(cam) != p0


def drag(b: Browser, sel: str, dx: float, dy: float = 0.0) -> None:
    """Drag the mouse across the element ``sel`` (left button), as a user orbits the camera."""
    x, y, w, h = b.evaluate(f"(() => {{ const r = document.querySelector('{sel}').getBoundingClientRect();"
                            " return [r.x, r.y, r.width, r.height] })()")
    cx, cy = x + w / 2, y + h / 2
    b.send("Input.dispatchMouseEvent", type="mouseMoved", x=cx, y=cy)
    b.send("Input.dispatchMouseEvent", type="mousePressed", x=cx, y=cy, button="left", buttons=1, clickCount=1)
    for k in range(1, 11):
        b.send("Input.dispatchMouseEvent", type="mouseMoved", x=cx + dx * k / 10, y=cy + dy * k / 10,
               button="left", buttons=1)
    b.send("Input.dispatchMouseEvent", type="mouseReleased", x=cx + dx, y=cy + dy, button="left", buttons=1,
           clickCount=1)


def test_compare_page_side_by_side_with_synchronised_viewers(site, browser):
    srv, ids = site
    browser.goto(f"{srv.url}/compare?run={ids['gt']}&run={ids['gt2']}")
    browser.wait_for("document.querySelectorAll('.viewer[data-state=ready]').length === 2", 60)
    browser.wait_for("[...document.querySelectorAll('.viewer')].every(v => v.dataset.errorState === 'ready')", 30)
    # the headline table: one row per run, the better PSNR starred
    assert browser.evaluate("document.querySelectorAll('#compare-headline tr[data-run]').length") == 2
    assert "0.800% ★" in browser.evaluate("document.querySelector('#compare-headline td.best').textContent")
    # PSNR against training time: a line per run
    browser.wait_for("document.getElementById('compare-time').dataset.state === 'ready'", 30)
    assert browser.evaluate("document.querySelector('#compare-time .chart h3').textContent").startswith("PSNR")
    assert browser.evaluate("document.querySelectorAll('#compare-time .chart svg path[stroke]').length") == 2
    cam = "SdfViewers.map(v => v.camera.position.toArray().map(x => +x.toFixed(4)))"
    a0, b0 = browser.evaluate(cam)
    assert np.allclose(a0, b0, atol=1e-3)  # the same scene: they start with the same camera
    drag(browser, ".compare-grid figure:nth-child(2) canvas", 120, 30)  # orbit the second viewer
    frames(browser, 30)
    a1, b1 = browser.evaluate(cam)
    assert not np.allclose(a1, a0, atol=1e-2) and np.allclose(a1, b1, atol=1e-3), (a0, a1, b1)
    browser.evaluate("document.querySelector('#viewer-tools input[value=error]').click()")
    browser.wait_for("[...document.querySelectorAll('.viewer')].every(v => v.dataset.mode === 'error')", 10)
    # one colour scale for both (the larger 95th percentile): the same colour is the same error
    bars = browser.evaluate("[...document.querySelectorAll('.viewer .colorbar')].map(c => c.hidden ? null : c.textContent)")
    assert len(bars) == 2 and bars[0] and bars[0] == bars[1]
    check_a11y(browser)
    assert browser.console_errors() == []


def check_a11y(b: Browser) -> None:
    """a11y basics of the open page: every form control and focusable widget has an accessible
    name, and Tab walks through them with a visible focus (an outline)."""
    unlabeled = b.evaluate("""[...document.querySelectorAll('input, select, textarea, button, [tabindex]')]
        .filter(e => e.type !== 'hidden' && !e.closest('label') && !e.getAttribute('aria-label')
                && !(e.id && document.querySelector(`label[for="${e.id}"]`)) && !(e.textContent || '').trim())
        .map(e => e.outerHTML.slice(0, 100))""")
    assert unlabeled == []
    seen, outlined = set(), 0
    for _ in range(25):
        b.send("Input.dispatchKeyEvent", type="keyDown", key="Tab", code="Tab", windowsVirtualKeyCode=9)
        b.send("Input.dispatchKeyEvent", type="keyUp", key="Tab", code="Tab", windowsVirtualKeyCode=9)
        tag, style = b.evaluate("(() => { const a = document.activeElement; const s = getComputedStyle(a);"
                                " return [a.outerHTML.slice(0, 60), s.outlineStyle + ' ' + s.outlineWidth] })()")
        seen.add(tag)
        outlined += not style.startswith("none")
    assert len(seen) >= 5 and outlined >= 5, (seen, outlined)


@pytest.mark.parametrize("page,ready", [
    ("/", None),
    ("/sweeps/sweeps--beta--20990101-000000-000000", "document.getElementById('sweep-parallel').dataset.state === 'ready'"),
])
def test_list_and_sweep_pages_are_labelled_and_reached_by_tab(site, browser, page, ready):
    srv, _ = site
    browser.goto(srv.url + page)
    if ready:
        browser.wait_for(ready, 60)
    check_a11y(browser)
    assert browser.console_errors() == []


def test_parallel_coordinates_lines_are_drawn_and_keyboard_brushing(site, browser):
    """The sweep's lines are on screen (pixels of the accent colour inside the plot), and a focused
    axis filters with the arrow keys and clears with Escape."""
    from PIL import Image
    srv, _ = site
    browser.goto(f"{srv.url}/sweeps/sweeps--beta--20990101-000000-000000")
    browser.wait_for("document.getElementById('sweep-parallel').dataset.state === 'ready'", 30)
    browser.evaluate("document.getElementById('sweep-parallel').scrollIntoView()")
    x, y, w, h = (int(round(v)) for v in browser.evaluate(
        "(() => { const r = document.querySelector('#sweep-parallel svg').getBoundingClientRect(); return [r.x, r.y, r.width, r.height] })()"))

    def accent() -> float:  # the share of the plot in the lines' colour (--accent at 75% over white)
        img = np.asarray(Image.open(io.BytesIO(browser.screenshot())).convert("RGB")).astype(float)[y:y + h, x:x + w]
        return float((np.abs(img - np.array([200, 96, 42])).sum(-1) < 90).mean())

    drawn = accent()
    browser.evaluate("document.querySelectorAll('#sweep-parallel path.job').forEach(p => p.style.display = 'none')")
    assert drawn > 0.003 and accent() < 0.1 * drawn, (drawn, accent())  # those pixels are the 6 lines
    browser.evaluate("document.querySelectorAll('#sweep-parallel path.job').forEach(p => p.style.display = '')")
    browser.evaluate("document.querySelector('#sweep-parallel g.axis').focus()")
    key = dict(type="keyDown", key="ArrowUp", code="ArrowUp", windowsVirtualKeyCode=38)
    dims = "document.querySelectorAll('#sweep-parallel path.job.dim').length"
    browser.send("Input.dispatchKeyEvent", **key)  # β: a brush over the middle value (0.05)
    assert browser.evaluate(dims) == 4
    for _ in range(3):  # moved up to the largest β (0.1), at the top of the axis
        browser.send("Input.dispatchKeyEvent", **key)
    assert browser.evaluate(dims) == 4 and browser.evaluate(
        "[...document.querySelectorAll('#sweep-parallel path.job:not(.dim)')].map(p => p.dataset.job).sort().join()") == "2,5"
    assert browser.evaluate("document.activeElement.classList.contains('axis')")  # the focus stays
    browser.send("Input.dispatchKeyEvent", type="keyDown", key="Escape", code="Escape", windowsVirtualKeyCode=27)
    assert browser.evaluate("document.querySelectorAll('#sweep-parallel path.job.dim').length") == 0
