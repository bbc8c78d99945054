"""Procedural test meshes made by this project: exact polygonal solids, not marching-cubes output.

Each is a closed, 2-manifold triangle mesh (:class:`~sdfrecon.geometry.mesh.Mesh`: float64 vertices, int64
faces, counter-clockwise seen from outside, so face normals point outwards), one connected
component, in its own coordinates (z up, roughly centred on the origin, units arbitrary):

* ``hex_nut`` — flat faces and sharp edges: a hexagonal prism 1.0 across flats and 0.45 high
  (z ∈ [−0.225, 0.225]) with a round through-hole (a 48-gon of radius 0.28). Built directly: the
  hexagon's boundary carries 48 vertices on the same rays as the hole's, so the top and bottom
  annuli are strips of quads between the two rings; the hexagon's six corners are among them.
* ``plane`` — thin parts: a capsule fuselage along x (length 2.0, radius 0.1), swept tapered main
  wings (span 1.8, root chord 0.35), a horizontal tail plate and a vertical fin, every plate
  :data:`PLANE_THICKNESS_FRAC` (1 %) of the bounding-box diagonal thick.
* ``rods`` — a stool: a disc seat (radius 0.6, thickness 0.05, top at z = 0.8) on four vertical
  legs and four cross rods between them, each rod of radius :data:`ROD_RADIUS_FRAC` (1.5 %) of the
  bounding-box diagonal.

Unions are exact mesh booleans by manifold3d (``trimesh.boolean.union(..., engine="manifold")``).
:func:`resolve_mesh_source` turns a dataset's ``path`` — a mesh file or ``procedural:<name>`` —
into a mesh, with :class:`~sdfrecon.config.errors.ConfigError` naming the field for bad input.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Callable

import numpy as np

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.mesh import Mesh, load_mesh

PREFIX = "procedural:"
PROCEDURAL = ("hex_nut", "plane", "rods")
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".vtk", ".vtp", ".off")

HEX_ACROSS_FLATS = 1.0
HEX_HEIGHT = 0.45
HOLE_RADIUS = 0.28
HOLE_SEGMENTS = 48

PLANE_THICKNESS_FRAC = 0.01
ROD_RADIUS_FRAC = 0.015


# -- helpers ------------------------------------------------------------------------------------

def _to_mesh(tm) -> Mesh:
    """A trimesh → :class:`Mesh` (float64 vertices, int64 faces)."""
    return Mesh(np.ascontiguousarray(tm.vertices, dtype=np.float64),
                np.ascontiguousarray(tm.faces, dtype=np.int64))


def _union(parts: list) -> Mesh:
    """Exact boolean union of closed trimesh solids (manifold3d); checked closed and connected."""
    import trimesh

    out = trimesh.boolean.union(parts, engine="manifold")
    out.merge_vertices()
    if not out.is_watertight or out.volume <= 0:
        raise RuntimeError("procedural mesh: the boolean union is not a closed, outward solid")
    return _to_mesh(out)


def _hull(points: np.ndarray):
    """The convex hull (trimesh) of points (K, 3): a plate of any convex planform."""
    import trimesh

    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))


def _cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, sections: int = 24):
    """A closed cylinder (trimesh) of ``radius`` with its axis from ``p0`` to ``p1``."""
    import trimesh

    return trimesh.creation.cylinder(radius=radius, segment=np.stack([p0, p1]).astype(float),
                                     sections=sections)


# -- the meshes -----------------------------------------------------------------------------------

def hex_nut() -> Mesh:
    """The hexagonal nut (see the module docstring): 192 vertices, 384 triangles, built directly.

    Rings (48 vertices each, vertex j at angle 7.5°·j): the hexagon's boundary (corners at 0°, 60°,
    …, so every 8th vertex is a corner and the rest lie on the flat sides) and the hole's 48-gon,
    each at the top (z = +h/2) and the bottom (z = −h/2)."""
    n = HOLE_SEGMENTS
    apothem = HEX_ACROSS_FLATS / 2
    theta = 2 * np.pi * np.arange(n) / n
    # distance from the axis to the hexagon along angle θ: the nearest flat's normal is at 30° + 60°k
    rel = theta % (np.pi / 3) - np.pi / 6  # signed angle to the nearest flat's normal
    r_out = apothem / np.cos(rel)
    ring = np.stack([np.cos(theta), np.sin(theta)], -1)
    h = HEX_HEIGHT / 2
    outer = ring * r_out[:, None]
    inner = ring * HOLE_RADIUS
    verts = np.concatenate([
        np.column_stack([outer, np.full(n, h)]),    # 0·n: outer top
        np.column_stack([outer, np.full(n, -h)]),   # 1·n: outer bottom
        np.column_stack([inner, np.full(n, h)]),    # 2·n: inner top
        np.column_stack([inner, np.full(n, -h)]),   # 3·n: inner bottom
    ])
    j = np.arange(n)
    k = (j + 1) % n
    ot, ob, it, ib = j, j + n, j + 2 * n, j + 3 * n
    ot1, ob1, it1, ib1 = k, k + n, k + 2 * n, k + 3 * n

    def quad(a, b, c, d):  # a→b→c→d counter-clockwise seen from outside
        return [np.stack([a, b, c], -1), np.stack([a, c, d], -1)]

    faces = np.concatenate(
        quad(it, ot, ot1, it1)      # top annulus, normal +z
        + quad(ib, ib1, ob1, ob)    # bottom annulus, normal −z
        + quad(ob, ob1, ot1, ot)    # outer walls, normal outwards
        + quad(ib, it, it1, ib1)    # hole walls, normal towards the axis
    ).astype(np.int64)
    return Mesh(verts.astype(np.float64), faces)


def _plane_dims() -> dict[str, float]:
    """The plane's dimensions; the plate thickness is 1 % of the diagonal of its bounding box,
    which the plates' thickness does not change (they are thinner than the fuselage)."""
    length, radius, span, fin_top = 2.0, 0.1, 1.8, 0.42
    diag = math.sqrt(length ** 2 + span ** 2 + (fin_top + radius) ** 2)
    return {"length": length, "radius": radius, "span": span, "fin_top": fin_top, "diagonal": diag,
            "thickness": PLANE_THICKNESS_FRAC * diag}


def plane() -> Mesh:
    """The aircraft (see the module docstring): fuselage x ∈ [−1, 1], wings y ∈ [−0.9, 0.9] in
    the plane z = 0, tail plate and fin at the back (x < 0), z up."""
    import trimesh

    d = _plane_dims()
    t, r = d["thickness"], d["radius"]
    fus = trimesh.creation.capsule(height=d["length"] - 2 * r, radius=r, count=[32, 32])
    fus.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))

    def plate_xy(planform: list[tuple[float, float]], z0: float) -> np.ndarray:  # extruded in z
        p = np.asarray(planform, float)
        return np.vstack([np.column_stack([p, np.full(len(p), z0 - t / 2)]),
                          np.column_stack([p, np.full(len(p), z0 + t / 2)])])

    half = d["span"] / 2
    # main wing: root chord 0.35 (x from 0.35 to 0.0), tip chord 0.18 swept back by 0.2
    wing = np.vstack([plate_xy([(0.35, 0.0), (0.0, 0.0), (-0.2, half), (-0.02, half)], 0.0),
                      plate_xy([(0.35, 0.0), (0.0, 0.0), (-0.2, -half), (-0.02, -half)], 0.0)])
    # each half is the hull of its own planform; they meet at the root chord, inside the fuselage
    w_right = _hull(wing[:8])
    w_left = _hull(wing[8:])
    tail = _hull(plate_xy([(-0.72, 0.0), (-0.92, 0.0), (-1.0, 0.32), (-0.88, 0.32)], 0.0))
    tail_l = _hull(plate_xy([(-0.72, 0.0), (-0.92, 0.0), (-1.0, -0.32), (-0.88, -0.32)], 0.0))
    fin_pts = np.asarray([(-0.70, 0.0), (-0.95, 0.0), (-1.0, d["fin_top"]), (-0.88, d["fin_top"])])
    fin = _hull(np.vstack([np.column_stack([fin_pts[:, 0], np.full(4, -t / 2), fin_pts[:, 1]]),
                           np.column_stack([fin_pts[:, 0], np.full(4, t / 2), fin_pts[:, 1]])]))
    return _union([fus, w_right, w_left, tail, tail_l, fin])


def _rods_dims() -> dict[str, float]:
    """The stool's dimensions; the rod radius is 1.5 % of its bounding box's diagonal, which the
    seat alone fixes (the legs stand inside its footprint)."""
    seat_r, seat_t, top = 0.6, 0.05, 0.8
    diag = math.sqrt((2 * seat_r) ** 2 * 2 + top ** 2)
    return {"seat_radius": seat_r, "seat_thickness": seat_t, "top": top, "leg_offset": 0.38,
            "cross_height": 0.3, "diagonal": diag, "rod_radius": ROD_RADIUS_FRAC * diag}


def rods() -> Mesh:
    """The stool (see the module docstring): feet at z = 0, the seat's top at z = 0.8, legs at
    (±0.38, ±0.38), cross rods at z = 0.3 joining neighbouring legs."""
    import trimesh

    d = _rods_dims()
    r, top, st = d["rod_radius"], d["top"], d["seat_thickness"]
    seat = trimesh.creation.cylinder(radius=d["seat_radius"], height=st, sections=64)
    seat.apply_translation((0, 0, top - st / 2))
    o = d["leg_offset"]
    corners = [np.array([sx * o, sy * o]) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    parts = [seat]
    for c in corners:  # legs end half-way into the seat
        parts.append(_cylinder(np.r_[c, 0.0], np.r_[c, top - st / 2], r))
    z = d["cross_height"]
    for a, b in zip(corners, corners[1:] + corners[:1]):  # axis to axis: the ends lie inside the legs
        parts.append(_cylinder(np.r_[a, z], np.r_[b, z], r))
    return _union(parts)


_BUILDERS: dict[str, Callable[[], Mesh]] = {"hex_nut": hex_nut, "plane": plane, "rods": rods}


@functools.lru_cache(maxsize=None)
def _cached(name: str) -> Mesh:
    return _BUILDERS[name]()


def procedural_mesh(name: str) -> Mesh:
    """Return the procedural mesh ``name`` (one of :data:`PROCEDURAL`; a fresh copy, built once
    per process). Raises :class:`ConfigError` (``dataset.path``) for an unknown name."""
    if name not in _BUILDERS:
        raise ConfigError("dataset.path", f"unknown procedural mesh {name!r}; expected one of "
                          + ", ".join(f"procedural:{n}" for n in PROCEDURAL))
    m = _cached(name)
    return Mesh(m.vertices.copy(), m.faces.copy())


def load_mesh_source(spec: str, field: str = "dataset.path") -> tuple[Mesh, str]:
    """Return ``(mesh, source)`` for a mesh file path or ``procedural:<name>``: the mesh and a
    description of where it came from (the resolved file path, or the spec itself). File paths are
    resolved like every dataset path (:func:`sdfrecon.config.root.resolve_path`: as given, else relative
    to the project root). Raises :class:`ConfigError` naming ``field`` for an unknown procedural
    name, a missing or unreadable file, or an unsupported file type."""
    from sdfrecon.config.root import resolve_path

    if spec is None or str(spec).strip() == "":
        raise ConfigError(field, "no mesh given (expected a mesh file or procedural:<name>)")
    s = str(spec).strip()
    if s.startswith(PREFIX):
        name = s[len(PREFIX):]
        try:
            return procedural_mesh(name), s
        except ConfigError as e:
            raise ConfigError(field, str(e)[len(e.field) + 2:]) from e
    p = resolve_path(s)
    if not p.is_file():
        raise ConfigError(field, f"{p}: mesh file not found (or use procedural:<name>, one of "
                          f"{', '.join(PROCEDURAL)})")
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise ConfigError(field, f"{p}: unsupported mesh type {p.suffix!r}; expected one of {MESH_SUFFIXES}")
    try:
        return load_mesh(p), str(p)
    except (ValueError, FileNotFoundError) as e:
        raise ConfigError(field, str(e)) from e


def resolve_mesh_source(spec: str, field: str = "dataset.path") -> Mesh:
    """Return the mesh of a mesh file path or ``procedural:<name>`` (see :func:`load_mesh_source`)."""
    return load_mesh_source(spec, field)[0]


def source_name(spec: str) -> str:
    """A short name for a mesh source: the procedural name, else the file's stem
    (``procedural:hex_nut`` → ``hex_nut``, ``../data/cow.obj`` → ``cow``)."""
    s = str(spec).strip()
    return s[len(PREFIX):] if s.startswith(PREFIX) else Path(s).stem
