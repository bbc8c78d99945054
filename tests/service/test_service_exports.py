"""A run's exports (task=export: ``<run>/export/<time>/`` with a record of its own) in the service:
listed by the API and on the run's page, their files served through the run, their meshes in the
viewer, and never listed as runs of their own. The records are written here, without training."""
from __future__ import annotations

import io
import json
import os
from datetime import timedelta
from pathlib import Path

import pytest

from sdfrecon.records import atomic, runs
from sdfrecon.records.scan import scan_run_dirs
from tests.service.svc_helpers import NOW, SECRET, gif_bytes, make_client, png_bytes, write_run

RUN_REL = "fit_images/torus/20261201-100000"
RUN = "fit_images--torus--20261201-100000"
BARE = "fit_images--torus--20261201-130000"  # a run without exports
DONE, FAILED = "20261201-110000", "20261201-120000"
DONE_ID = f"{RUN}--export--{DONE}"
T0 = NOW - timedelta(hours=3)


def textured_glb() -> bytes:
    """A small box with a UV map and a PNG texture embedded, as trimesh writes task=export's GLB."""
    import numpy as np
    import trimesh
    from PIL import Image

    box = trimesh.creation.box()
    uv = np.c_[box.vertices[:, 0] + 0.5, box.vertices[:, 1] + 0.5]
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.open(io.BytesIO(png_bytes((10, 200, 30)))))
    return box.export(file_type="glb")


def write_export(run_dir: Path, root: Path, name: str, *, status: str, started, summary=None,
                 files: dict[str, tuple[str, bytes]] | None = None, error=None) -> Path:
    """Write an export's record (task export, source: the run) and its files ``{path: (kind, bytes)}``
    into ``<run_dir>/export/<name>/``, as task=export does."""
    files = files or {}
    d = write_run(root, str((run_dir / runs.EXPORTS_NAME / name).relative_to(root)), task="export", scene="torus",
                  status=status, started=started, summary=summary,
                  overrides=["task=export", f"run={run_dir}", "task.resolution=128"],
                  config={"task": {"name": "export", "resolution": 128}, "run": str(run_dir)},
                  artifacts=[{"path": p, "kind": k} for p, (k, _) in files.items()], error=error)
    for p, (_, data) in files.items():
        (d / p).parent.mkdir(parents=True, exist_ok=True)
        (d / p).write_bytes(data)
    rec = json.loads((d / runs.RECORD_NAME).read_text())
    rec["source"] = {"id": RUN, "dir": str(run_dir), "task": "fit_images", "scene": "torus"}
    atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
    return d


@pytest.fixture(scope="module")
def exports_tree(tmp_path_factory, sphere_ply) -> Path:
    """A fit_images run with a completed textured export and a later failed one, and a run without exports."""
    root = tmp_path_factory.mktemp("runs")
    run_dir = write_run(root, RUN_REL, task="fit_images", started=T0, summary={"psnr": 30.0},
                        artifacts=[{"path": "mesh.ply", "kind": "mesh"}])
    (run_dir / "mesh.ply").write_bytes(sphere_ply.read_bytes())
    write_export(run_dir, root, DONE, status="completed", started=T0 + timedelta(hours=1),
                 summary={"resolution": 128, "mesh_level": 0.0025, "mesh_level_reason": "the silhouette level",
                          "vertices": 482, "faces": 960, "components": 1, "texture_size": 64,
                          "texture_coverage": 0.61},
                 files={"mesh.ply": ("mesh", sphere_ply.read_bytes()), "textured.glb": ("textured_mesh", textured_glb()),
                        "textured.obj": ("textured_mesh", b"mtllib textured.mtl\nv 0 0 0\n"),
                        "textured.mtl": ("material", b"newmtl material0\nmap_Kd textured.png\n"),
                        "textured.png": ("texture", png_bytes((10, 200, 30))),
                        "views/rgb_000.png": ("image", png_bytes()), "views/rgb_001.png": ("image", png_bytes()),
                        "views/rgb.gif": ("gif", gif_bytes())})
    write_export(run_dir, root, FAILED, status="failed", started=T0 + timedelta(hours=2),
                 error={"type": "ConfigError", "message": "task.clean: the cleaning left no face of the mesh"})
    write_run(root, "fit_images/torus/20261201-130000", task="fit_images", started=T0 + timedelta(hours=4))
    return root


@pytest.fixture(scope="module")
def ex_client(exports_tree, tmp_path_factory):
    # the run page offers the viewer where three.js is installed: a stand-in, so that this test
    # does not depend on the front-end setup (test_service_files checks that)
    web = tmp_path_factory.mktemp("web")
    (web / "three").mkdir()
    (web / "three" / "package.json").write_text("{}")
    with make_client(exports_tree, tmp_path_factory.mktemp("glb-cache"), web_modules=web) as c:
        yield c


def test_api_lists_a_runs_exports_newest_first(ex_client):
    r = ex_client.get(f"/api/runs/{RUN}/exports")
    assert r.status_code == 200
    d = r.json()
    assert d["run_id"] == RUN and d["total"] == 2 and [x["name"] for x in d["items"]] == [FAILED, DONE]
    failed, done = d["items"]
    assert failed["status"] == "failed" and failed["error"]["type"] == "ConfigError" and failed["files"] == []
    assert failed["meshes"] == [] and failed["faces"] is None
    assert done["status"] == "completed" and done["dir"] == f"export/{DONE}" and done["record_id"] == DONE_ID
    assert (done["resolution"], done["level"], done["faces"], done["vertices"], done["components"],
            done["texture_size"]) == (128, 0.0025, 960, 482, 1, 64)
    assert done["level_reason"] == "the silhouette level" and done["summary"]["texture_coverage"] == 0.61
    assert "task.resolution=128" in done["overrides"] and done["url"] == f"/runs/{RUN}#export-{DONE}"
    files = {f["path"]: f for f in done["files"]}
    assert set(files) == {f"export/{DONE}/{n}" for n in ("mesh.ply", "textured.glb", "textured.obj", "textured.mtl",
                                                          "textured.png", "views/rgb_000.png", "views/rgb_001.png",
                                                          "views/rgb.gif")}
    glb = files[f"export/{DONE}/textured.glb"]
    assert glb["exists"] and glb["kind"] == "textured_mesh" and glb["media_type"] == "model/gltf-binary"
    assert glb["url"] == f"/api/runs/{RUN}/files/export/{DONE}/textured.glb" and glb["size"] > 0
    assert files[f"export/{DONE}/textured.mtl"]["media_type"] == "model/mtl"
    meshes = {mm["path"]: mm for mm in done["meshes"]}
    assert set(meshes) == {f"export/{DONE}/mesh.ply", f"export/{DONE}/textured.glb"}
    ply = meshes[f"export/{DONE}/mesh.ply"]
    assert ply["name"] == f"export--{DONE}--mesh" and ply["format"] == "ply"
    assert ply["glb_url"] == f"/api/runs/{RUN}/meshes/export--{DONE}--mesh.glb"
    assert meshes[f"export/{DONE}/textured.glb"]["glb_url"] == glb["url"]  # served as it is
    assert ex_client.get("/api/runs/nope/exports").status_code == 404


def test_run_detail_carries_its_exports(ex_client):
    d = ex_client.get(f"/api/runs/{RUN}").json()
    assert [x["name"] for x in d["exports"]] == [FAILED, DONE]
    assert [mm["name"] for mm in d["meshes"]] == ["mesh"]  # the run's own meshes stay its own
    s = ex_client.get("/openapi.json").json()
    assert "/api/runs/{run_id}/exports" in s["paths"] and "ExportList" in s["components"]["schemas"]


def test_run_without_exports(ex_client, exports_tree):
    assert ex_client.get(f"/api/runs/{BARE}/exports").json() == {"run_id": BARE, "total": 0, "items": []}
    assert ex_client.get(f"/api/runs/{BARE}").json()["exports"] == []
    assert 'id="exports"' not in ex_client.get(f"/runs/{BARE}").text
    # an empty export folder, or one whose entries are no run directories, holds no export
    bare = exports_tree / "fit_images/torus/20261201-130000"
    (bare / "export" / "notes").mkdir(parents=True)
    try:
        assert ex_client.get(f"/api/runs/{BARE}/exports").json()["total"] == 0
    finally:
        (bare / "export" / "notes").rmdir()
        (bare / "export").rmdir()


def test_run_page_lists_exports_with_their_files_and_viewer(ex_client):
    html = ex_client.get(f"/runs/{RUN}").text
    assert 'id="exports"' in html and f'id="export-{DONE}"' in html and f'id="export-{FAILED}"' in html
    for name in ("mesh.ply", "textured.glb", "textured.obj", "textured.mtl", "textured.png"):
        assert f'href="/api/runs/{RUN}/files/export/{DONE}/{name}"' in html, name
    assert "64²" in html and ">960<" in html and "0.0025" in html
    # the new views: the GIF shown, the frames folded under one line
    assert f'<img src="/api/runs/{RUN}/files/export/{DONE}/views/rgb.gif"' in html and "2 view images" in html
    assert f'href="/api/runs/{RUN}/files/export/{DONE}/views/rgb_001.png"' in html
    assert "the cleaning left no face of the mesh" in html
    # the viewer offers the run's mesh, then the export's, each picked by its GLB
    ply_glb = f"/api/runs/{RUN}/meshes/export--{DONE}--mesh.glb"
    tex_glb = f"/api/runs/{RUN}/files/export/{DONE}/textured.glb"
    own = html.index(f'<option value="/api/runs/{RUN}/meshes/mesh.glb"')
    assert own < html.index(f'<option value="{ply_glb}"') and f'<option value="{tex_glb}"' in html
    assert f'data-view-mesh="{ply_glb}"' in html and f'data-view-mesh="{tex_glb}"' in html


def test_export_files_and_meshes_are_served(ex_client, exports_tree, sphere_ply):
    export_dir = exports_tree / RUN_REL / "export" / DONE
    r = ex_client.get(f"/api/runs/{RUN}/files/export/{DONE}/textured.glb")
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    assert r.content == (export_dir / "textured.glb").read_bytes()
    import trimesh
    back = trimesh.load(io.BytesIO(r.content), file_type="glb")
    geom = next(iter(back.geometry.values()))
    assert geom.visual.kind == "texture" and geom.visual.material.baseColorTexture is not None
    mtl = ex_client.get(f"/api/runs/{RUN}/files/export/{DONE}/textured.mtl")
    assert mtl.status_code == 200 and mtl.headers["content-type"] == "model/mtl" and b"map_Kd" in mtl.content
    # mesh.ply converted for the viewer, and as stored
    g = ex_client.get(f"/api/runs/{RUN}/meshes/export--{DONE}--mesh.glb")
    assert g.status_code == 200 and g.headers["content-type"] == "model/gltf-binary" and g.content[:4] == b"glTF"
    p = ex_client.get(f"/api/runs/{RUN}/meshes/export--{DONE}--mesh.ply")
    assert p.status_code == 200 and p.content == sphere_ply.read_bytes()
    assert ex_client.get(f"/api/runs/{RUN}/meshes/mesh.ply").content == (exports_tree / RUN_REL / "mesh.ply").read_bytes()
    for name in (f"export--{FAILED}--mesh.glb", "export--nope--mesh.glb", "export--..--mesh.glb",
                 f"export--{DONE}--textured.png", f"export--{DONE}.glb"):
        assert ex_client.get(f"/api/runs/{RUN}/meshes/{name}").status_code == 404, name
    assert ex_client.get(f"/api/runs/{RUN}/files/export/{DONE}/run.json").status_code == 200
    assert ex_client.get(f"/api/runs/{RUN}/files/export/{DONE}/%2E%2E/%2E%2E/mesh.ply").status_code == 404


def test_exports_are_not_runs_of_the_list(ex_client, exports_tree):
    listed = ex_client.get("/api/runs").json()
    assert listed["total"] == 2 and {r["id"] for r in listed["items"]} == {RUN, BARE}
    assert ex_client.get("/api/runs?task=export").json()["total"] == 0
    # asking for an export's id does not make it a run (the index never descends into a run)
    assert ex_client.get(f"/api/runs/{DONE_ID}").status_code == 404
    assert ex_client.get(f"/runs/{DONE_ID}").status_code == 404
    assert ex_client.get("/api/runs").json()["total"] == 2
    assert ex_client.get("/api/health").json()["n_runs"] == 2
    assert [d.relative_to(exports_tree).as_posix() for d in scan_run_dirs(exports_tree)] == \
        [RUN_REL, "fit_images/torus/20261201-130000"]


def test_exports_outside_the_run_are_neither_listed_nor_served(tmp_path, outside_dir):
    root = tmp_path / "runs"
    a = write_run(root, "fit_images/torus/a", task="fit_images")
    b = write_run(root, "fit_images/torus/b", task="fit_images")
    # a's export folder is a link out of the runs directory, holding an export with a secret
    elsewhere = tmp_path / "elsewhere"
    write_export(elsewhere, tmp_path, DONE, status="completed", started=T0,
                 files={"textured.png": ("texture", SECRET)})
    os.symlink(elsewhere / "export", a / "export")
    # b's export lists files that leave it: through '..' and through a link
    write_export(b, root, DONE, status="completed", started=T0, files={})
    d = b / "export" / DONE
    (d / "leak.png").symlink_to(outside_dir / "secret.png")
    rec = json.loads((d / runs.RECORD_NAME).read_text())
    rec["artifacts"] = [{"path": "../../../a/run.json", "kind": "record"}, {"path": "leak.png", "kind": "texture"},
                        {"path": "/etc/passwd", "kind": "texture"}]
    atomic.atomic_write_json(d / runs.RECORD_NAME, rec)
    with make_client(root, tmp_path / "cache") as c:
        assert c.get("/api/runs/fit_images--torus--a/exports").json()["total"] == 0
        assert c.get(f"/api/runs/fit_images--torus--a/files/export/{DONE}/textured.png").status_code == 404
        x = c.get("/api/runs/fit_images--torus--b/exports").json()["items"][0]
        assert [f["exists"] for f in x["files"]] == [False, False, False] and x["meshes"] == []
        r = c.get(f"/api/runs/fit_images--torus--b/files/export/{DONE}/leak.png")
        assert r.status_code == 404 and SECRET not in r.content
        assert SECRET not in c.get("/runs/fit_images--torus--b").content
