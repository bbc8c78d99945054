"""The robustness benchmark (issue 31): the generated shapes keep their families' promises, the
split is fixed by the seed, a scene reads back through ``dataset=nerf_synthetic``, the summary
counts a collapse, and the script writes a row end to end."""
from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from tests.benchmarks.helpers import REPO

sys.path.insert(0, str(REPO / "benchmarks"))

import bench_robust as br  # noqa: E402
import robust_shapes as rs  # noqa: E402

# the benchmark scripts end to end: `make test-bench` (.ci/run runs it), not `make test`
pytestmark = pytest.mark.bench


@pytest.fixture(scope="module")
def built() -> dict[str, rs.Shape]:
    return {s.name: rs.build(s) for s in rs.SHAPES}


def test_the_shape_list_covers_the_families():
    assert len(rs.SHAPES) >= 16 and len(set(rs.BY_NAME)) == len(rs.SHAPES)
    fams = [s.family for s in rs.SHAPES]
    assert set(fams) == set(rs.FAMILIES) and len(rs.FAMILIES) >= 7
    assert all(fams.count(f) >= 2 for f in rs.FAMILIES)


def test_every_shape_is_closed_outward_and_inside_the_bound(built):
    for name, sh in built.items():
        m = sh.mesh
        assert rs.is_watertight(m), name
        v, f = m.vertices, m.faces
        vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
        assert vol > 0, f"{name}: faces point inwards"
        assert np.linalg.norm(v, axis=1).max() <= rs.MAX_RADIUS < rs.BOUND_RADIUS, name
        if sh.spec.family != "multi_part":
            assert m.n_components() == 1, f"{name}: {m.n_components()} components"


def test_is_watertight_catches_an_open_mesh(built):
    m = built["genus_60"].mesh
    from sdfrecon.geometry.mesh import Mesh

    assert not rs.is_watertight(Mesh(m.vertices, m.faces[1:]))  # one triangle missing
    assert not rs.is_watertight(Mesh(m.vertices, np.concatenate([m.faces[:1, ::-1], m.faces[1:]])))  # one flipped


def test_shapes_are_deterministic_per_seed(built):
    for spec in (rs.BY_NAME["thin_rods_13"], rs.BY_NAME["multi_part_40"], rs.BY_NAME["small_offcentre_51"]):
        again = rs.build(spec)
        assert np.array_equal(again.mesh.vertices, built[spec.name].mesh.vertices)
        assert np.array_equal(again.mesh.faces, built[spec.name].mesh.faces)
    other = rs.build(rs.ShapeSpec("multi_part", 42))
    assert other.mesh.n_vertices != built["multi_part_40"].mesh.n_vertices or not np.allclose(
        other.mesh.vertices, built["multi_part_40"].mesh.vertices)


def test_the_split_is_by_seed_half_and_half_every_family_in_both():
    dev, test = rs.shapes_of("dev"), rs.shapes_of("test")
    assert len(dev) == len(test) == len(rs.SHAPES) // 2 and len(test) >= 8
    assert all(s.seed % 2 == 0 for s in dev) and all(s.seed % 2 == 1 for s in test)
    for fam in rs.FAMILIES:
        assert any(s.family == fam for s in dev) and any(s.family == fam for s in test), fam
    # the thin rods' two variants are each in both halves
    variants = {(rs.build(s).meta["variant"], s.split) for s in rs.SHAPES if s.family == "thin_rods"}
    assert variants == {(v, h) for v in ("stool", "frame") for h in ("dev", "test")}
    assert rs.shapes_of("all") == list(rs.SHAPES)
    with pytest.raises(KeyError):
        rs.shapes_of("test", ["no_such_shape"])


def test_the_scan_sets_extra_dev_shapes_are_dev_closed_plates_on_a_body():
    """EXTRA_DEV (winged: plates cantilevered from a body) is dev by seed, not in the robust
    benchmark's list, built by name, closed, in one piece, its plates 0.3–1.0 px thick and level
    within 35° (20° of pitch, 15° of tilt)."""
    assert rs.EXTRA_DEV and all(s.split == "dev" for s in rs.EXTRA_DEV)
    assert not {s.name for s in rs.EXTRA_DEV} & set(rs.BY_NAME)
    for spec in rs.EXTRA_DEV:
        sh = rs.build(spec.name)
        m = sh.mesh
        assert rs.is_watertight(m) and m.n_components() == 1 and rs.genus_of(m) == 0, spec.name
        assert np.linalg.norm(m.vertices, axis=1).max() <= rs.MAX_RADIUS
        assert 0.3 <= sh.meta["thickness_px"] <= 1.0 and 2 <= sh.meta["n_plates"] <= 4
        assert 0.003 < sh.meta["thickness"] / np.linalg.norm(np.ptp(m.vertices, axis=0)) < 0.02
        # the plates' faces dominate the area and face up or down
        v, f = m.vertices, m.faces
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        area = np.linalg.norm(n, axis=1)
        level = np.abs(n[:, 2]) / np.maximum(area, 1e-12) > math.cos(math.radians(35))
        assert area[level].sum() > 0.5 * area.sum(), spec.name
    with pytest.raises(KeyError, match="winged_80"):
        rs.build("winged_81")


def _slice_points(mesh, point, normal):
    """Where the mesh's edges cross the plane through ``point`` with ``normal``."""
    s = (mesh.vertices - point) @ normal
    f = mesh.faces
    out = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        sa, sb = s[f[:, a]], s[f[:, b]]
        cross = (sa > 0) != (sb > 0)
        va, vb = mesh.vertices[f[cross, a]], mesh.vertices[f[cross, b]]
        t = (sa[cross] / (sa[cross] - sb[cross]))[:, None]
        out.append(va + t * (vb - va))
    return np.concatenate(out)


def test_thin_rods_are_one_to_three_pixels_wide_in_the_mesh(built):
    assert abs(rs.PX - 2 * 4.0 * math.tan(math.radians(20)) / 128) < 1e-12
    for spec in (s for s in rs.SHAPES if s.family == "thin_rods"):
        sh = built[spec.name]
        assert sh.meta["rods"]
        for p0, p1, r in sh.meta["rods"]:
            assert 1.0 <= 2 * r / rs.PX <= 3.0, (spec.name, 2 * r / rs.PX)
            p0, p1 = np.asarray(p0), np.asarray(p1)
            axis = (p1 - p0) / np.linalg.norm(p1 - p0)
            clean = 0
            for t in (0.3, 0.4, 0.5, 0.6, 0.7):  # cross-sections along the rod (where no other rod crosses it)
                at = p0 + t * (p1 - p0)
                pts = _slice_points(sh.mesh, at, axis)
                d = np.linalg.norm(pts[np.linalg.norm(pts - at, axis=1) < 1.5 * r] - at, axis=1)
                # a polygon of 16 sides inscribed in the circle of radius r about the axis
                clean += len(d) >= 16 and d.max() <= r * (1 + 1e-6) and d.min() >= r * math.cos(math.pi / 16) * (1 - 1e-6)
            assert clean >= 3, (spec.name, p0, p1)


def test_the_families_claims_hold(built):
    for spec in rs.SHAPES:
        sh, m = built[spec.name], built[spec.name].mesh
        if spec.family == "multi_part":
            assert 2 <= m.n_components() <= 20 and m.n_components() == sh.meta["n_parts"]
        elif spec.family == "genus":  # χ = 2 − 2g for one closed component
            g = (2 - rs.euler_characteristic(m)) / 2
            assert g == sh.meta["n_holes"] >= 2 and rs.genus_of(m) == g
        elif spec.family == "small_offcentre":
            c = (m.vertices.min(0) + m.vertices.max(0)) / 2
            reach = np.linalg.norm(m.vertices - c, axis=1).max()
            assert 0.9 * rs.SMALL_RADIUS <= reach <= rs.SMALL_RADIUS == pytest.approx(0.3 * 1.5)
            assert np.linalg.norm(c) >= 0.5  # off centre
        elif spec.family == "thin_plates":
            assert 1.5 <= sh.meta["thickness_px"] <= 3.0 and sh.meta["n_fins"] >= 2
        elif spec.family == "tubes_knots":
            assert 2 <= sh.meta["tube_diameter_px"] <= 4 and sh.meta["tube_radius"] < 0.5 * sh.meta["strand_gap"]
            assert rs.genus_of(m) == 1  # a tube closed on itself
        elif spec.family == "deep_concave":
            import trimesh

            tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
            assert sh.meta["depth_over_width"] >= 1.5 and tm.volume < 0.6 * tm.convex_hull.volume
    assert all(rs.genus_of(built[s.name].mesh) > 1 for s in rs.SHAPES if s.family == "genus")


def test_a_scene_reads_back_through_nerf_synthetic(tmp_path, built):
    from common import compose_cfg
    from sdfrecon.data.split import load_multiview

    sh = built["tubes_knots_31"]
    folder, truth = rs.write_scene(sh, tmp_path / "shapes", n_views=6, n_test=2, size=16, supersample=1)
    assert folder.name == sh.name and truth.is_file()
    for split, n in (("train", 4), ("test", 2)):
        frames = json.loads((folder / f"transforms_{split}.json").read_text())["frames"]
        assert len(frames) == n
    cfg = compose_cfg(["task=fit_images", *br.scene_overrides(folder, truth, tmp_path, size=16)])
    split = load_multiview(cfg.dataset, seed=0)
    assert len(split.train_idx) == 4 and len(split.eval_idx) == 2
    assert split.full.bound_radius == 1.5 and split.full.bound_center.abs().max() == 0
    assert split.gt_points is not None and np.linalg.norm(split.gt_points, axis=1).max() <= rs.MAX_RADIUS
    for cam in split.full.cameras:  # the layout's cameras: distance 4 from the origin, 16²
        assert abs(float(cam.center.norm()) - rs.CAMERA_DISTANCE) < 1e-4 and cam.width == 16
    assert float(split.full.masks.sum()) > 0


def _row(shape: str, status: str = "completed", cd=0.004, nc=0.97, f=0.95, split="test", setting="default", seed=0):
    spec = rs.BY_NAME[shape]
    ev = {"chamfer_l1_frac": cd, "normal_consistency": nc, "fscore": f, "psnr": 25.0}
    return {"shape": shape, "family": spec.family, "split": split, "setting": setting, "seed": seed,
            "status": status, "wall_s": 10.0, "evals": [ev]}


def test_the_summary_counts_a_collapse_in_the_rate_and_the_worst():
    test = [s.name for s in rs.shapes_of("test")]
    rows = [_row(n, cd=0.002 + 0.0005 * k) for k, n in enumerate(test)]
    (whole, *_fam) = br.summarize(rows)
    assert whole["n"] == 8 and whole["collapse_rate"] == 0 and whole["target_met"] is True
    assert whole["worst_chamfer_l1_frac"] == pytest.approx(0.0055) and whole["median_nc"] == pytest.approx(0.97)
    # a collapse with a mesh: its own Chamfer is the worst, and the target is missed
    rows[3] = _row(test[3], "collapsed", cd=0.08, nc=0.5, f=0.1)
    whole = br.summarize(rows)[0]
    assert whole["collapsed"] == 1 and whole["collapse_rate"] == pytest.approx(1 / 8)
    assert whole["success_rate"] == pytest.approx(7 / 8)
    assert whole["worst_chamfer_l1_frac"] == pytest.approx(0.08) and whole["worst_shape"] == test[3]
    assert whole["target_met"] is False
    # a collapse without a mesh: an infinite Chamfer ("collapsed"), NC and F count as 0
    rows[0] = _row(test[0], "collapsed", cd=None, nc=None, f=None)
    summary = br.summarize(rows)
    whole = summary[0]
    assert whole["worst_is_collapse"] and whole["worst_chamfer_l1_frac"] is None and whole["worst_shape"] == test[0]
    fam = next(s for s in summary if s["family"] == rs.BY_NAME[test[0]].family)
    assert fam["collapse_rate"] == pytest.approx(1 / fam["n"]) and fam["worst_is_collapse"]
    thin = [r for r in rows if r["family"] in rs.THIN_FAMILIES]
    assert whole["n_thin"] == len(thin) and whole["min_fscore_thin"] == 0.0
    assert "collapsed" in "\n".join(br.summary_table(summary))
    # most of a half collapsed without meshes: the median itself is a collapse
    rows = [_row(n, "collapsed", cd=None, nc=None, f=None) for n in test[:5]] + [_row(n) for n in test[5:]]
    whole = br.summarize(rows)[0]
    assert whole["median_is_collapse"] and whole["median_chamfer_l1_frac"] is None and whole["median_nc"] == 0.0
    # fewer than 8 shapes: no verdict; the halves and settings are summarised apart
    rows = [_row(test[0]), _row(test[1], setting="no_masks"), _row("genus_60", split="dev")]
    groups = {(s["split"], s["setting"]) for s in br.summarize(rows) if s["family"] is None}
    assert groups == {("test", "default"), ("test", "no_masks"), ("dev", "default")}
    assert all(s["target_met"] is None for s in br.summarize(rows) if s["family"] is None)


def test_each_thin_family_must_reach_the_f_score_target():
    """Rods and knots at F 1.0 must not carry the plates at 0.62: the median over all thin shapes
    passes, the plates' family does not, and the verdict says missed."""
    test = [s.name for s in rs.shapes_of("test")]
    rows = [_row(n, cd=0.002, f=0.62 if rs.BY_NAME[n].family == "thin_plates" else 1.0) for n in test]
    whole = br.summarize(rows)[0]
    assert whole["median_fscore_thin"] == pytest.approx(1.0) and whole["thin_family_fscore"]["thin_plates"] == 0.62
    assert set(whole["thin_family_fscore"]) == set(rs.THIN_FAMILIES) and whole["target_met"] is False
    table = "\n".join(br.section({"results": rows, "summary": br.summarize(rows), "meta": {}}))
    assert "| 1.000 (thin_plates 0.620) | MISSED |" in table
    rows = [_row(n, cd=0.002, f=0.91) for n in test]
    assert br.summarize(rows)[0]["target_met"] is True


def test_md_only_summarises_again_by_the_rules_of_now(tmp_path):
    """A results file keeps the summary of the run that wrote it; --md-only derives it anew."""
    test = [s.name for s in rs.shapes_of("test")]
    rows = [_row(n, cd=0.002, f=0.62 if rs.BY_NAME[n].family == "thin_plates" else 1.0) for n in test]
    out, md = tmp_path / "robust.json", tmp_path / "BENCHMARKS.md"
    stale = [dict(br.summarize(rows)[0], target_met=True)]
    out.write_text(json.dumps({"results": rows, "summary": stale, "meta": {}}))
    assert br.main(["--md-only", "--md", str(md), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["summary"][0]["target_met"] is False and "MISSED" in md.read_text()


def test_merge_replaces_by_shape_setting_and_seed(tmp_path):
    path = tmp_path / "robust.json"
    old = [_row("genus_61", cd=0.1), _row("genus_61", seed=1), _row("genus_61", setting="no_masks")]
    path.write_text(json.dumps({"results": old}))
    merged = br.merge(path, [_row("genus_61", cd=0.2)])
    assert len(merged) == 3 and merged[-1]["evals"][0]["chamfer_l1_frac"] == 0.2
    assert sorted((r["setting"], r["seed"]) for r in merged) == [("default", 0), ("default", 1), ("no_masks", 0)]


def test_the_sheet_is_kept_where_a_scored_mesh_is_not_on_this_disk(tmp_path, capsys):
    png = tmp_path / "robust.png"
    png.write_bytes(b"an earlier sheet")
    row = dict(_row("genus_61", cd=0.1), run_dir=str(tmp_path / "elsewhere"))
    assert br.contact_sheet([row], png, tmp_path / "work") is None
    assert png.read_bytes() == b"an earlier sheet" and "genus_61" in capsys.readouterr().err


def test_section_without_results_says_not_yet_run(tmp_path):
    md = tmp_path / "BENCHMARKS.md"
    md.write_text("# Benchmarks\n\n## Capture layouts against the Blender layout\n\nx\n\n## Hash-grid\n\ny\n")
    br.write_section(md, None)
    text = md.read_text()
    assert "not yet run" in text and text.index("## Robustness") < text.index("## Hash-grid")
    br.write_section(md, None)  # in place: once
    assert md.read_text().count("## Robustness") == 1 and "thin_rods_13" in md.read_text()


def test_the_script_writes_a_row_end_to_end(tmp_path):
    out, md = tmp_path / "robust.json", tmp_path / "BENCHMARKS.md"
    out.write_text(json.dumps({"results": [_row("genus_60", split="dev")]}))  # an earlier row: kept
    extra = ";".join(["task.train.steps=20", "task.eval.resolution=32", "task.mesh.resolution=32",
                      "task.train.batch_rays=128", "renderer.n_coarse=8", "renderer.n_fine=8",
                      "renderer.occupancy.resolution=16", "dataset.n_gt_points=2000", "task.metrics.n_samples=2000",
                      "task.mesh.vertex_colors=false"])
    rc = br.main(["--only", "genus_61", "--size", "16", "--n-views", "6", "--n-test", "2", "--supersample", "1",
                  "--max-seconds", "0", "--work", str(tmp_path / "work"), "--out", str(out), "--md", str(md),
                  "--extra", extra, "--first-seed", "1"])
    assert rc == 0
    data = json.loads(out.read_text())
    # --first-seed 1: the new row is seed 1's, trained with seed=1
    assert {(r["shape"], r["seed"]) for r in data["results"]} == {("genus_60", 0), ("genus_61", 1)}
    row = next(r for r in data["results"] if r["shape"] == "genus_61")
    assert row["split"] == "test" and row["family"] == "genus" and row["shape_seed"] == 61
    assert row["status"] in ("completed", "collapsed") and row["setting"] == "default"
    assert "seed=1" in row["overrides"]
    assert "dataset=nerf_synthetic" in row["overrides"] and any(o.startswith("dataset.gt_mesh=") for o in row["overrides"])
    (ev,) = row["evals"]
    assert ev["steps"] == 20 and ev["psnr"] > 0 and 0 < ev["chamfer_l1_frac"] < 1
    assert all(k in ev for k in ("seconds", "accuracy_frac", "completeness_frac", "fscore", "fscore_05",
                                 "normal_consistency", "components"))
    assert row["wall_s"] > ev["train_seconds"] and row["overhead_s"] > 0
    assert {s["split"] for s in data["summary"]} == {"dev", "test"}
    assert (tmp_path / "robust.png").stat().st_size > 2000
    assert "genus_61" in md.read_text() and "not yet run" not in md.read_text()
