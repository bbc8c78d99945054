"""Files, meshes and pages through the ASGI test client: media types, ETag/304, ranges, GLB, HTML."""
from __future__ import annotations

import json
import os
import re
import struct
import time
from html.parser import HTMLParser
from urllib.parse import urlsplit

import pytest

from service.app import vendor_available
from service.deps import Settings
from service.files import parse_range
from tests.service.svc_helpers import COMPLEX_FAILED, CORRUPT, SECRET, SWEEP, TORUS, gif_bytes, make_client, png_bytes

FILES = f"/api/runs/{TORUS}/files"
MESHES = f"/api/runs/{TORUS}/meshes"


def test_images_and_gifs_with_media_types(client):
    r = client.get(f"{FILES}/views/rgb_000.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content == png_bytes() and r.headers["accept-ranges"] == "bytes"
    assert r.headers["content-length"] == str(len(r.content))
    g = client.get(f"{FILES}/turntable.gif")
    assert g.status_code == 200 and g.headers["content-type"] == "image/gif" and g.content == gif_bytes()
    m = client.get(f"{FILES}/metrics.jsonl")
    assert m.headers["content-type"] == "application/x-ndjson"
    assert client.get(f"{FILES}/run.json").headers["content-type"] == "application/json"


def test_etag_and_304(client):
    r = client.get(f"{FILES}/views/rgb_000.png")
    tag = r.headers["etag"]
    assert tag.startswith('"') and tag.endswith('"')
    again = client.get(f"{FILES}/views/rgb_000.png", headers={"If-None-Match": tag})
    assert again.status_code == 304 and again.content == b"" and again.headers["etag"] == tag
    for header in (f'W/{tag}', f'"x", {tag}', "*"):
        assert client.get(f"{FILES}/views/rgb_000.png", headers={"If-None-Match": header}).status_code == 304
    assert client.get(f"{FILES}/views/rgb_000.png", headers={"If-None-Match": '"other"'}).status_code == 200


def test_range_requests(client):
    full = client.get(f"{FILES}/turntable.gif").content
    n = len(full)
    r = client.get(f"{FILES}/turntable.gif", headers={"Range": "bytes=0-9"})
    assert r.status_code == 206 and r.content == full[:10]
    assert r.headers["content-range"] == f"bytes 0-9/{n}" and r.headers["content-length"] == "10"
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": "bytes=10-"}).content == full[10:]
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": "bytes=-5"}).content == full[-5:]
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": f"bytes=5-{n + 100}"}).content == full[5:]
    bad = client.get(f"{FILES}/turntable.gif", headers={"Range": f"bytes={n}-"})
    assert bad.status_code == 416 and bad.headers["content-range"] == f"bytes */{n}"
    # a malformed or multi-part range is ignored (whole file), as RFC 9110 allows
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": "bytes=0-1,4-5"}).status_code == 200
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": "lines=1-2"}).status_code == 200
    tag = client.get(f"{FILES}/turntable.gif").headers["etag"]
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": "bytes=0-3", "If-Range": tag}).status_code == 206
    assert client.get(f"{FILES}/turntable.gif", headers={"Range": "bytes=0-3", "If-Range": '"old"'}).status_code == 200


def test_parse_range():
    assert parse_range("bytes=0-0", 10) == (0, 0)
    assert parse_range("bytes=-20", 10) == (0, 9)
    assert parse_range("bytes=9-1", 10) is None
    assert parse_range("bytes=-0", 10) == "unsatisfiable"
    assert parse_range("bytes=0-", 0) == "unsatisfiable"
    assert parse_range("bytes=-", 10) is None


def test_head(client):
    r = client.head(f"{FILES}/turntable.gif")
    assert r.status_code == 200 and r.content == b"" and int(r.headers["content-length"]) == len(gif_bytes())
    assert client.head(f"{MESHES}/mesh.glb").headers["content-type"] == "model/gltf-binary"


def test_only_allowed_files_inside_the_run_are_served(client):
    # (the test client normalises dot segments; test_service_live.py sends raw paths)
    for path in ("missing.png", "notes.py", ".hidden.png", "leak.png", "escape/secret.png",
                 "escape/secret.txt", "views", "views/", "../../../../etc/passwd", "%2e%2e/run.json",
                 "/etc/passwd", ".hydra/config.yaml", "views\\rgb_000.png"):
        r = client.get(f"{FILES}/{path}")
        assert r.status_code == 404, path
        assert SECRET not in r.content
    # the same file through another run's id is refused (it is not inside that run)
    assert client.get(f"/api/runs/{COMPLEX_FAILED}/files/../20260101-000000-000001/mesh.ply").status_code == 404


def glb_json(data: bytes) -> dict:
    magic, version, length = struct.unpack("<4sII", data[:12])
    assert magic == b"glTF" and version == 2 and length == len(data)
    chunk_len, chunk_type = struct.unpack("<I4s", data[12:20])
    assert chunk_type == b"JSON"
    return json.loads(data[20:20 + chunk_len])


def test_meshes_as_ply_and_glb(tmp_path, fresh_tree, sphere_ply):
    with make_client(fresh_tree, tmp_path / "cache") as c:
        glb_cache = c.app.state.sdf.glb
        ply = c.get(f"{MESHES}/mesh.ply")
        assert ply.status_code == 200 and ply.headers["content-type"] == "application/ply"
        assert ply.content == sphere_ply.read_bytes()
        assert c.get(f"{MESHES}/mesh").content == ply.content  # no suffix: as stored
        r = c.get(f"{MESHES}/mesh.glb")
        assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
        gltf = glb_json(r.content)
        attrs = gltf["meshes"][0]["primitives"][0]["attributes"]
        assert "POSITION" in attrs and "NORMAL" in attrs
        assert gltf["accessors"][attrs["NORMAL"]]["count"] == gltf["accessors"][attrs["POSITION"]]["count"]
        assert glb_cache.conversions == 1
        # cached: no second conversion; ETag/304 and ranges work on the converted file too
        tag = r.headers["etag"]
        assert c.get(f"{MESHES}/mesh.glb").content == r.content and glb_cache.conversions == 1
        assert c.get(f"{MESHES}/mesh.glb", headers={"If-None-Match": tag}).status_code == 304
        assert c.get(f"{MESHES}/mesh.glb", headers={"Range": "bytes=0-3"}).content == b"glTF"
        assert len(list((tmp_path / "cache").glob("*.glb"))) == 1
        # a nested mesh by its served name or file name
        assert c.get(f"{MESHES}/meshes--coarse.glb").status_code == 200
        assert c.get(f"{MESHES}/coarse.ply").status_code == 200
        # an edited mesh is converted again, with a new ETag
        mesh = fresh_tree / "render/torus/20260101-000000-000001/mesh.ply"
        import pyvista as pv
        pv.Cube().triangulate().save(str(mesh))
        os.utime(mesh, ns=(time.time_ns(), time.time_ns() + 10_000_000))
        r2 = c.get(f"{MESHES}/mesh.glb")
        assert r2.status_code == 200 and r2.content != r.content and r2.headers["etag"] != tag
        assert glb_cache.conversions == 3
        # unconvertible, unknown, listed-but-missing
        bad = c.get(f"{MESHES}/broken.glb")
        assert bad.status_code == 422 and "broken" in bad.json()["detail"]
        assert c.get(f"{MESHES}/nope.glb").status_code == 404
        assert c.get(f"{MESHES}/mesh.obj").status_code == 404
        mesh.unlink()
        assert c.get(f"{MESHES}/mesh.glb").status_code == 404
        assert c.get(f"{MESHES}/mesh.ply").status_code == 404


def _coloured_sphere_ply(path):
    """A sphere whose vertex colours are a function of position (red above z = 0, blue below),
    saved by Mesh.save_ply as task=fit_images writes mesh.ply; returns (path, mesh)."""
    import numpy as np
    import pyvista as pv

    from sdfrecon.geometry.mesh import Mesh

    poly = pv.Sphere(theta_resolution=24, phi_resolution=24).triangulate()
    v = np.asarray(poly.points, float)
    colors = np.where(v[:, 2:] > 0, [230, 40, 20], [20, 60, 200]).astype(np.uint8)
    mesh = Mesh(v, poly.faces.reshape(-1, 4)[:, 1:].astype(np.int64), colors=colors)
    return mesh.save_ply(path), mesh


def test_glb_of_a_coloured_ply_carries_its_vertex_colours(tmp_path, sphere_ply):
    import io

    import numpy as np
    import trimesh

    from service.glb import mesh_to_glb, srgb_to_linear

    path, mesh = _coloured_sphere_ply(tmp_path / "coloured.ply")
    data = mesh_to_glb(path)
    gltf = glb_json(data)
    attrs = gltf["meshes"][0]["primitives"][0]["attributes"]
    assert {"POSITION", "NORMAL", "COLOR_0"} <= set(attrs)
    color = gltf["accessors"][attrs["COLOR_0"]]
    assert color["count"] == gltf["accessors"][attrs["POSITION"]]["count"] == mesh.n_vertices
    assert color["componentType"] == 5121 and color["normalized"]  # unsigned bytes
    back = trimesh.load(io.BytesIO(data), file_type="glb", process=False)
    (geom,) = back.geometry.values()
    assert geom.visual.kind == "vertex"
    rgba = np.asarray(geom.visual.vertex_colors)
    # vertices are matched by position (the export keeps their order, but say what matters)
    order = {tuple(np.round(x, 5)): i for i, x in enumerate(mesh.vertices)}
    idx = [order[tuple(np.round(x, 5))] for x in np.asarray(geom.vertices, float)]
    # glTF's COLOR_0 is linear: the PLY's sRGB values decoded (230 → 202, 40 → 5, 200 → 147)
    linear = np.rint(255 * srgb_to_linear(mesh.colors[idx] / 255.0))
    assert np.abs(rgba[:, :3] - linear).max() <= 1 and (rgba[:, 3] == 255).all()
    assert srgb_to_linear(np.array([0.0, 1.0])).tolist() == [0.0, 1.0]
    # a mesh without colours gets none
    plain = glb_json(mesh_to_glb(sphere_ply))["meshes"][0]["primitives"][0]["attributes"]
    assert "COLOR_0" not in plain and "NORMAL" in plain


def test_coloured_mesh_served_as_glb(tmp_path, fresh_tree):
    _coloured_sphere_ply(fresh_tree / "render/torus/20260101-000000-000001/mesh.ply")
    with make_client(fresh_tree, tmp_path / "cache") as c:
        r = c.get(f"{MESHES}/mesh.glb")
        assert r.status_code == 200
        assert "COLOR_0" in glb_json(r.content)["meshes"][0]["primitives"][0]["attributes"]


class LinkParser(HTMLParser):
    """Collects every src/href of script, link, img and a tags."""

    def __init__(self):
        super().__init__()
        self.refs: list[tuple[str, str]] = []
        self.importmaps: list[str] = []
        self._in_map = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href"):
            if a.get(key):
                self.refs.append((tag, a[key]))
        self._in_map = tag == "script" and a.get("type") == "importmap"

    def handle_data(self, data):
        if self._in_map:
            self.importmaps.append(data)

    def handle_endtag(self, tag):
        self._in_map = False


def page_refs(html: str) -> list[tuple[str, str]]:
    p = LinkParser()
    p.feed(html)
    refs = list(p.refs)
    for m in p.importmaps:
        refs += [("importmap", u) for u in json.loads(m)["imports"].values()]
    return refs


PAGES = ["/", "/?status=failed&sort=rays_per_second", f"/runs/{TORUS}", f"/runs/{CORRUPT}",
         f"/runs/{COMPLEX_FAILED}", "/sweeps", f"/sweeps/{SWEEP}", "/compare",
         f"/compare?run={TORUS}&run={SWEEP}--0", "/docs"]


@pytest.mark.parametrize("path", PAGES)
def test_pages_reference_only_local_assets(client, path):
    r = client.get(path)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    refs = page_refs(r.text)
    assert refs
    for tag, url in refs:
        parts = urlsplit(url)
        assert parts.scheme in ("", "data"), (tag, url)  # no http(s) to any host: no CDN
        assert not url.startswith("//"), url
        if tag in ("script", "link", "importmap", "img") and parts.scheme == "":
            target = url if url.startswith("/") else "/" + url
            if tag == "importmap" and target.endswith("/"):
                continue
            assert client.get(target).status_code == 200, (path, url)
    assert not re.search(r"""(src|href)\s*=\s*["']https?://""", r.text)


def test_run_page_content(client):
    html = client.get(f"/runs/{TORUS}").text
    assert 'id="viewer"' in html and f"/api/runs/{TORUS}/meshes/mesh.glb" in html
    assert f"/api/runs/{TORUS}/files/turntable.gif" in html and "views/rgb_000.png" in html
    assert '"three": "/vendor/three/build/three.module.js"' in html
    assert "missing</span>" in html  # the artifact that is listed but absent
    failed = client.get(f"/runs/{COMPLEX_FAILED}").text
    assert "RuntimeError: boom" in failed
    assert client.get("/runs/nope", headers={"Accept": "text/html"}).status_code == 404
    assert client.get("/sweeps/nope").status_code == 404


def test_runs_page_filters_sorts_and_pages(client):
    html = client.get("/?scene=complex").text
    assert COMPLEX_FAILED in html and TORUS not in html
    html = client.get("/?limit=2&sort=id&order=asc").text
    assert "more →" in html and "of 11" in html
    assert "expected key=value" in client.get("/?param=bad").text


def test_docs_are_self_hosted(client):
    html = client.get("/docs").text
    assert "/vendor/swagger-ui/swagger-ui-bundle.js" in html and "/vendor/swagger-ui/swagger-ui.css" in html
    assert "cdn" not in html.lower()
    assert client.get("/vendor/swagger-ui/swagger-ui-bundle.js").status_code == 200
    assert client.get("/redoc").status_code == 404


def test_front_end_libraries_are_installed():
    v = vendor_available(Settings(runs_dir="."))
    assert v == {"three": True, "swagger-ui-dist": True}, "run: bash scripts/setup_service.sh"


def test_pages_without_front_end_libraries(runs_tree, tmp_path):
    with make_client(runs_tree, tmp_path / "cache", web_modules=tmp_path / "none") as c:
        assert "needs three.js" in c.get(f"/runs/{TORUS}").text
        assert c.get("/docs").status_code == 503
        assert c.get("/vendor/three/build/three.module.js").status_code == 404
