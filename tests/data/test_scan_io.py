"""Point scans (sdfrecon/data/scan_io.py): every format read, written and refused with the file named."""
from __future__ import annotations

import numpy as np
import pytest

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.scan_io import SCAN_SUFFIXES, VIEW_REACH, read_scan, write_scan

N = 40


def cloud(n: int = N, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on a sphere of radius 2 about (1, 2, 3), their outward normals, origins 5 m further out."""
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    pts = 2 * v + [1.0, 2.0, 3.0]
    return pts, v, pts + 5 * v


def ply_header(fmt: str, props: list[str], n: int, before: str = "", after: str = "") -> bytes:
    return ("ply\nformat %s 1.0\ncomment by hand\n%selement vertex %d\n%s%send_header\n"
            % (fmt, before, n, "".join(f"property {p}\n" for p in props), after)).encode("ascii")


def test_ply_round_trip_without_normals(tmp_path):
    pts, _, _ = cloud()
    write_scan(tmp_path / "a.ply", pts)
    s = read_scan(tmp_path / "a.ply")
    assert s.points.dtype == np.float64 and np.allclose(s.points, pts, atol=1e-6)
    assert s.normals is None and s.origins is None
    head = (tmp_path / "a.ply").read_bytes()[:200]
    assert b"binary_little_endian" in head and b"property float x" in head
    assert list(tmp_path.iterdir()) == [tmp_path / "a.ply"]  # no temporary file left behind


def test_ply_round_trip_with_normals_and_origins(tmp_path):
    pts, nrm, org = cloud()
    write_scan(tmp_path / "n.ply", pts, 3 * nrm)  # read back at unit length
    s = read_scan(tmp_path / "n.ply")
    assert np.allclose(s.normals, nrm, atol=1e-6) and s.origins is None
    write_scan(tmp_path / "n.ply", pts, nrm, org)  # overwrites
    s = read_scan(tmp_path / "n.ply")
    assert np.allclose(s.points, pts, atol=1e-6) and np.allclose(s.normals, nrm, atol=1e-6)
    assert np.allclose(s.origins, org, atol=1e-5)
    write_scan(tmp_path / "o.ply", pts, origins=org)
    s = read_scan(tmp_path / "o.ply")
    assert s.normals is None and np.allclose(s.origins, org, atol=1e-5)


@pytest.mark.parametrize("suffix", [".xyz", ".txt"])
def test_text_round_trip_is_exact_and_keeps_origins_without_normals(tmp_path, suffix):
    pts, nrm, org = cloud()
    write_scan(tmp_path / f"a{suffix}", pts, origins=org)  # 6 columns, named by the '# columns:' line
    s = read_scan(tmp_path / f"a{suffix}")
    assert np.array_equal(s.points, pts) and np.array_equal(s.origins, org) and s.normals is None
    write_scan(tmp_path / f"b{suffix}", pts, nrm, org)
    s = read_scan(tmp_path / f"b{suffix}")
    assert np.allclose(s.normals, nrm, atol=1e-12) and np.array_equal(s.origins, org)


def test_ascii_ply_with_faces_after_vertices_and_extra_properties(tmp_path):
    pts, nrm, _ = cloud()
    rows = "".join(f"{x:.17g} {y:.17g} {z:.17g} 200 {a:.9g} {b:.9g} {c:.9g} 7\n"
                   for (x, y, z), (a, b, c) in zip(pts, nrm))
    props = ["double x", "double y", "double z", "uchar red", "float nx", "float ny", "float nz", "int label"]
    head = ply_header("ascii", props, N, after="element face 1\nproperty list uchar int vertex_indices\n")
    # the face element's line follows the vertices and is ignored
    (tmp_path / "a.ply").write_bytes(head + rows.encode() + b"3 0 1 2\n")
    s = read_scan(tmp_path / "a.ply")
    assert np.array_equal(s.points, pts) and np.allclose(s.normals, nrm, atol=1e-6)


def test_ascii_ply_with_a_face_element_first_is_skipped(tmp_path):
    pts, _, _ = cloud()
    head = ply_header("ascii", ["float x", "float y", "float z"], N,
                      before="element face 2\nproperty list uchar int vertex_indices\n")
    body = "3 0 1 2\n4 0 1 2 3\n" + "".join(" ".join(map(str, r)) + "\n" for r in pts)
    (tmp_path / "f.ply").write_bytes(head + body.encode())
    assert np.allclose(read_scan(tmp_path / "f.ply").points, pts)


def test_big_endian_ply_of_mixed_types(tmp_path):
    pts, nrm, org = cloud()
    dt = np.dtype([("x", ">f8"), ("y", ">f8"), ("z", ">f4"), ("flags", ">u2"), ("nx", ">f4"), ("ny", ">f4"),
                   ("nz", ">f4"), ("sensor_x", ">f8"), ("sensor_y", ">f8"), ("sensor_z", ">f8")])
    rec = np.zeros(N, dt)
    for i, c in enumerate("xyz"):
        rec[c], rec["n" + c], rec["sensor_" + c] = pts[:, i], nrm[:, i], org[:, i]
    head = ply_header("binary_big_endian", ["double x", "double y", "float z", "ushort flags", "float nx",
                                            "float ny", "float nz", "double sensor_x", "double sensor_y",
                                            "double sensor_z"], N)
    (tmp_path / "be.ply").write_bytes(head + rec.tobytes())
    s = read_scan(tmp_path / "be.ply")
    assert np.array_equal(s.points[:, :2], pts[:, :2]) and np.allclose(s.points[:, 2], pts[:, 2], atol=1e-6)
    assert np.allclose(s.normals, nrm, atol=1e-6) and np.array_equal(s.origins, org)


def test_binary_ply_with_a_face_element_first_is_refused_clearly(tmp_path):
    pts, _, _ = cloud()
    head = ply_header("binary_little_endian", ["float x", "float y", "float z"], N,
                      before="element face 1\nproperty list uchar int vertex_indices\n")
    (tmp_path / "f.ply").write_bytes(head + bytes([3]) + np.arange(3, dtype="<i4").tobytes()
                                     + pts.astype("<f4").tobytes())
    with pytest.raises(ConfigError, match="'face' with list properties before its vertex element") as e:
        read_scan(tmp_path / "f.ply")
    assert e.value.field == "dataset.path" and str(e.value).startswith(f"dataset.path: {tmp_path / 'f.ply'}:")


def test_view_directions_put_origins_beyond_the_box(tmp_path):
    pts, nrm, _ = cloud()
    view = np.array([0.0, 0.0, 2.0])  # not unit: normalised on reading
    (tmp_path / "v.xyz").write_text("".join("%.17g %.17g %.17g %g %g %g\n" % (*p, *view) for p in pts))
    s = read_scan(tmp_path / "v.xyz", columns="x y z view_x view_y view_z")
    reach = VIEW_REACH * np.linalg.norm(pts.max(0) - pts.min(0))
    assert np.allclose(s.origins - s.points, [0.0, 0.0, reach])
    assert (s.origins[:, 2] > pts[:, 2].max() + 3 * np.linalg.norm(pts.max(0) - pts.min(0))).all()
    # the same as PLY properties
    rec = np.hstack([pts, np.tile([1.0, 0.0, 0.0], (N, 1))]).astype("<f4")
    props = [f"float {c}" for c in ("x", "y", "z", "view_x", "view_y", "view_z")]
    head = ply_header("binary_little_endian", props, N)
    (tmp_path / "v.ply").write_bytes(head + rec.tobytes())
    s = read_scan(tmp_path / "v.ply")
    assert np.allclose(s.origins - s.points, [reach, 0.0, 0.0], atol=1e-4)


@pytest.mark.parametrize("k", [3, 6, 9])
def test_xyz_columns_by_count(tmp_path, k):
    pts, nrm, org = cloud()
    table = np.hstack([pts, nrm, org])[:, :k]
    text = "# a comment\n" + "".join(", ".join("%.17g" % v for v in r) + "  # trailing\n" for r in table)
    (tmp_path / "c.xyz").write_text(text)
    s = read_scan(tmp_path / "c.xyz")
    assert np.array_equal(s.points, pts)
    assert (s.normals is None) == (k < 6) and (s.origins is None) == (k < 9)
    if k >= 6:
        assert np.allclose(s.normals, nrm, atol=1e-12)
    if k == 9:
        assert np.array_equal(s.origins, org)


def test_explicit_columns_skip_columns(tmp_path):
    pts, nrm, _ = cloud()
    junk = np.full((N, 3), np.nan)  # skipped columns may hold anything numeric, NaN included
    np.savetxt(tmp_path / "s.txt", np.hstack([pts, junk, nrm]))
    s = read_scan(tmp_path / "s.txt", columns="x y z _ _ _ nx ny nz")
    assert np.array_equal(s.points, pts) and np.allclose(s.normals, nrm, atol=1e-12)
    s = read_scan(tmp_path / "s.txt", columns="nx,ny,nz,_,_,_,x,y,z")  # commas, any order
    assert np.array_equal(s.points, nrm) and np.allclose(s.normals, pts / np.linalg.norm(pts, axis=1)[:, None])


@pytest.mark.parametrize("columns,match", [
    (None, "4 columns per row.*give dataset.columns"),
    ("x y z", "names 3 columns, the file has 4"),
    ("x y z w", r"unknown name\(s\) \['w'\]"),
    ("x y x _", r"\['x'\] named twice"),
    ("x y z nx", "has nx of nx ny nz; give all three or none"),
    ("x y _ _", "has x y of x y z; all three are needed"),
])
def test_bad_columns_name_dataset_columns(tmp_path, columns, match):
    pts, _, _ = cloud()
    np.savetxt(tmp_path / "four.xyz", np.hstack([pts, np.ones((N, 1))]))
    with pytest.raises(ConfigError, match=match) as e:
        read_scan(tmp_path / "four.xyz", columns=columns)
    assert e.value.field == "dataset.columns" and str(tmp_path / "four.xyz") in str(e.value)


def test_leica_pts_with_count_line_intensity_and_colour(tmp_path):
    pts, _, _ = cloud()
    rows = "".join(f"{x:.6f} {y:.6f} {z:.6f} -1200 255 128 0\n" for x, y, z in pts)
    (tmp_path / "scan.pts").write_text(f"{N}\n{rows}")
    s = read_scan(tmp_path / "scan.pts")
    assert s.points.shape == (N, 3) and np.allclose(s.points, pts, atol=1e-6) and s.normals is None
    s = read_scan(tmp_path / "scan.pts", columns="x y z _ nx ny nz")  # colour as normals, to show columns apply
    assert np.allclose(s.normals, np.tile([255, 128, 0], (N, 1)) / np.hypot(255, 128))


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_and_laz_within_the_scale(tmp_path, suffix):
    laspy = pytest.importorskip("laspy")
    pts, nrm, _ = cloud()
    pts = pts + [500000.0, 4000000.0, 100.0]  # georeferenced: what the offsets are for
    las = laspy.create(point_format=3, file_version="1.2")
    las.header.scales = [0.001, 0.001, 0.001]
    las.header.offsets = [500000.0, 4000000.0, 0.0]
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    las.write(str(tmp_path / f"a{suffix}"))
    s = read_scan(tmp_path / f"a{suffix}")
    assert np.abs(s.points - pts).max() <= 0.0005 + 1e-9 and s.normals is None and s.origins is None
    las.add_extra_dims([laspy.ExtraBytesParams(name=n, type=np.float32) for n in ("nx", "ny", "nz")])
    las.nx, las.ny, las.nz = nrm[:, 0], nrm[:, 1], nrm[:, 2]
    las.write(str(tmp_path / f"n{suffix}"))
    s = read_scan(tmp_path / f"n{suffix}")
    assert np.allclose(s.normals, nrm, atol=1e-6)


def test_e57_two_scans_give_each_its_scanner_position(tmp_path):
    pye57 = pytest.importorskip("pye57")
    a, _, _ = cloud(30, seed=1)
    b, _, _ = cloud(25, seed=2)
    t_a, t_b = np.array([10.0, 0.0, 1.5]), np.array([-4.0, 7.0, 2.0])
    quarter = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # w x y z: 90° about z
    with pye57.E57(str(tmp_path / "s.e57"), mode="w") as e:
        e.write_scan_raw({"cartesianX": a[:, 0], "cartesianY": a[:, 1], "cartesianZ": a[:, 2]},
                         translation=t_a, rotation=np.array([1.0, 0.0, 0.0, 0.0]))
        e.write_scan_raw({"cartesianX": b[:, 0], "cartesianY": b[:, 1], "cartesianZ": b[:, 2]},
                         translation=t_b, rotation=quarter)
    s = read_scan(tmp_path / "s.e57")
    rot_b = np.stack([-b[:, 1], b[:, 0], b[:, 2]], 1)  # 90° about z
    assert np.allclose(s.points, np.vstack([a + t_a, rot_b + t_b]), atol=1e-5)  # float32 in the file
    assert np.array_equal(s.origins[:30], np.tile(t_a, (30, 1)))
    assert np.array_equal(s.origins[30:], np.tile(t_b, (25, 1)))


def test_sensor_argument_and_the_files_own_origins(tmp_path):
    pts, nrm, org = cloud()
    np.save(tmp_path / "p.npy", np.hstack([pts, nrm]))
    s = read_scan(tmp_path / "p.npy", sensor=[0, 0, 10])
    assert np.array_equal(s.origins, np.tile([0.0, 0.0, 10.0], (N, 1))) and np.allclose(s.normals, nrm)
    np.savez(tmp_path / "o.npz", vertices=pts, origins=org)
    assert np.array_equal(read_scan(tmp_path / "o.npz", sensor=[0, 0, 10]).origins, org)  # the file's win
    np.savez(tmp_path / "s.npz", xyz=pts, sensor=np.array([1.0, 2.0, 30.0]))
    s = read_scan(tmp_path / "s.npz", sensor=[0, 0, 10])  # the file's one sensor position wins too
    assert np.array_equal(s.origins, np.tile([1.0, 2.0, 30.0], (N, 1)))
    for bad in ([1, 2], [0, np.nan, 1], "up"):
        with pytest.raises(ConfigError, match="sensor must be three finite numbers") as e:
            read_scan(tmp_path / "p.npy", sensor=bad)
        assert e.value.field == "dataset.sensor"


def test_npz_keys(tmp_path):
    pts, nrm, _ = cloud()
    np.savez(tmp_path / "k.npz", stuff=pts, verts=pts + 1, normals=nrm)
    assert np.array_equal(read_scan(tmp_path / "k.npz").points, pts + 1)
    assert np.array_equal(read_scan(tmp_path / "k.npz", key="stuff").points, pts)
    with pytest.raises(ConfigError, match=r"no array 'pts'; the file holds \['stuff', 'verts', 'normals'\]") as e:
        read_scan(tmp_path / "k.npz", key="pts")
    assert e.value.field == "dataset.key"


@pytest.mark.parametrize("suffix", [".npy", ".xyz", ".ply"])
def test_nan_rows_are_counted_with_the_first_row(tmp_path, suffix):
    pts, _, _ = cloud()
    pts[[7, 20]] = [np.nan, 0.0, np.inf]
    path = tmp_path / f"nan{suffix}"
    np.save(path, pts) if suffix == ".npy" else write_scan(path, pts)
    with pytest.raises(ConfigError, match=r"2 point\(s\) contain NaN or Inf \(first at row 7\)") as e:
        read_scan(path)
    assert e.value.field == "dataset.path" and str(path) in str(e.value)


def test_zero_normals_and_nan_normals_are_refused(tmp_path):
    pts, nrm, _ = cloud()
    nrm[5] = 0.0
    write_scan(tmp_path / "z.ply", pts, nrm)
    with pytest.raises(ConfigError, match=r"1 of the normals have zero length \(first at row 5\)"):
        read_scan(tmp_path / "z.ply")
    nrm[9] = np.nan
    np.savez(tmp_path / "n.npz", points=pts, normals=nrm)
    with pytest.raises(ConfigError, match=r"1 row\(s\) of normals contain NaN or Inf \(first at row 9\)"):
        read_scan(tmp_path / "n.npz")


def test_unsupported_missing_and_unreadable_files(tmp_path):
    (tmp_path / "a.obj").write_text("v 0 0 0\n")
    with pytest.raises(ConfigError, match="unsupported point file type '.obj'") as e:
        read_scan(tmp_path / "a.obj")
    assert e.value.field == "dataset.path" and str(SCAN_SUFFIXES) in str(e.value)
    with pytest.raises(ConfigError, match="nope.las: file not found"):
        read_scan(tmp_path / "nope.las")
    for name, data in (("g.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nproperty float x\n"
                                 b"property float y\nproperty float z\nend_header\n\x00\x01"),
                       ("g.e57", b"not an e57 file"), ("g.laz", b"\x00" * 64), ("g.npy", b"garbage")):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ConfigError, match="cannot read points") as e:
            read_scan(tmp_path / name)
        assert str(e.value).startswith(f"dataset.path: {tmp_path / name}:")
    with pytest.raises(ConfigError, match="columns name the columns of a text file") as e:
        read_scan(tmp_path / "g.ply", columns="x y z")
    assert e.value.field == "dataset.columns"


def test_messages_shared_with_read_points(tmp_path):
    np.save(tmp_path / "few.npy", cloud(5)[0])
    with pytest.raises(ConfigError, match=r"few.npy: only 5 points; at least 16 are needed"):
        read_scan(tmp_path / "few.npy")
    np.save(tmp_path / "same.npy", np.ones((20, 3)))
    with pytest.raises(ConfigError, match="same.npy: all points coincide"):
        read_scan(tmp_path / "same.npy")
    (tmp_path / "empty.xyz").write_text("# nothing\n")
    with pytest.raises(ConfigError, match="empty.xyz: the point set is empty"):
        read_scan(tmp_path / "empty.xyz")


@pytest.mark.parametrize("binary", [True, False])
def test_pyvista_and_trimesh_plys_give_points_and_normals(tmp_path, binary):
    pv = pytest.importorskip("pyvista")
    pts, nrm, _ = cloud()
    poly = pv.PolyData(pts)
    poly.point_data["Normals"] = nrm.astype(np.float32)  # VTK's PLY writer saves these as nx ny nz
    poly.save(str(tmp_path / "pv.ply"), binary=binary)
    s = read_scan(tmp_path / "pv.ply")
    assert np.allclose(s.points, pts, atol=1e-6) and np.allclose(s.normals, nrm, atol=1e-6)
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.export(str(tmp_path / "tm.ply"), encoding="binary" if binary else "ascii", vertex_normal=True)
    s = read_scan(tmp_path / "tm.ply")
    assert np.allclose(s.points, mesh.vertices, atol=1e-6)
    assert np.allclose(s.normals, mesh.vertex_normals, atol=1e-5)


def test_write_scan_refuses_bad_input(tmp_path):
    pts, nrm, _ = cloud()
    with pytest.raises(ValueError, match="not '.las'"):
        write_scan(tmp_path / "a.las", pts)
    with pytest.raises(ValueError, match=r"normals must have shape \(40, 3\)"):
        write_scan(tmp_path / "a.ply", pts, nrm[:10])
    assert not list(tmp_path.iterdir())
