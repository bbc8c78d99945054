"""Triangle meshes: a small NumPy container with PLY output, sampling and connectivity.

Kept free of torch so that meshing, metrics and the service can share it. Coordinates are
whatever the producer says (marching cubes returns the network's normalised coordinates; tasks
map them back to the input's original coordinates before saving). Vertex colours, when a mesh has
them, are 8-bit RGB in the colour space of the images they came from (sRGB for photographs and
the synthetic renders), written to PLY as ``red green blue`` uchar vertex properties.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdfrecon.records.atomic import atomic_file


def similarity_scale(m: np.ndarray) -> float | None:
    """The scale s of a 4×4 similarity ``[[s·R, t], [0, 1]]`` (R orthogonal), or None when ``m`` is
    not one (the loaders' world transforms, :meth:`Mesh.similarity`)."""
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all() or not np.allclose(m[3], [0, 0, 0, 1]):
        return None
    a = m[:3, :3]
    s = abs(float(np.linalg.det(a))) ** (1.0 / 3.0)
    if not s > 0 or not np.allclose(a.T @ a, s * s * np.eye(3), atol=1e-6 * s * s):
        return None
    return s


@dataclass
class Mesh:
    """Vertices (V, 3) float64, triangles (F, 3) int64, optional unit vertex normals (V, 3) and
    optional vertex colours (V, 3) uint8 RGB."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.colors is not None:
            self.colors = _as_colors(self.colors, len(self.vertices))

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def face_areas(self) -> np.ndarray:
        """Return the area of each triangle (F,)."""
        v = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def face_normals(self) -> np.ndarray:
        """Return unit normals of the triangles (F, 3), by their winding."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)

    def area(self) -> float:
        """Total surface area."""
        return float(self.face_areas().sum())

    def bbox_diagonal(self) -> float:
        """Length of the axis-aligned bounding box's diagonal (0 for a mesh without vertices)."""
        if self.n_vertices == 0:
            return 0.0
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))

    def vertex_normals(self) -> np.ndarray:
        """Return unit vertex normals (V, 3): the stored ones, else the area-weighted mean of the
        adjacent triangles' normals (by their winding; zero for a vertex no triangle uses)."""
        if self.normals is not None:
            return np.asarray(self.normals, dtype=np.float64)
        v = self.vertices[self.faces]
        fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # length = twice the area: area-weighted
        acc = np.zeros((self.n_vertices, 3))
        for k in range(3):
            np.add.at(acc, self.faces[:, k], fn)
        return acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-30)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Return ``n`` points uniformly distributed over the surface (area-weighted) and the
        normals of the triangles they lie on, each (n, 3)."""
        if self.n_faces == 0:
            raise ValueError("cannot sample an empty mesh")
        areas = self.face_areas()
        total = areas.sum()
        if not total > 0:
            raise ValueError("cannot sample a mesh of zero area")
        f = rng.choice(self.n_faces, size=n, p=areas / total)
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = self.vertices[self.faces[f]]
        pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return pts, self.face_normals()[f]

    def component_labels(self) -> tuple[int, np.ndarray]:
        """Return (number of connected components, component label per face)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        if self.n_faces == 0:
            return 0, np.zeros(0, dtype=np.int64)
        f = self.faces
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
        cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
        adj = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)),
                         shape=(self.n_vertices, self.n_vertices))
        _, vlabel = connected_components(adj, directed=False)
        flabel = vlabel[f[:, 0]]
        uniq, flabel = np.unique(flabel, return_inverse=True)
        return int(len(uniq)), flabel

    def n_components(self) -> int:
        """Number of connected components (by shared vertices)."""
        return self.component_labels()[0]

    def largest_component(self) -> "Mesh":
        """Return the connected component with the most faces (vertices re-indexed)."""
        n, labels = self.component_labels()
        if n <= 1:
            return self
        keep = labels == np.bincount(labels).argmax()
        return self.subset_faces(keep)

    def subset_faces(self, keep: np.ndarray) -> "Mesh":
        """Return the mesh made of the faces where ``keep`` is true (unused vertices dropped)."""
        faces = self.faces[keep]
        used, inv = np.unique(faces.reshape(-1), return_inverse=True)
        normals = self.normals[used] if self.normals is not None else None
        colors = self.colors[used] if self.colors is not None else None
        return Mesh(self.vertices[used], inv.reshape(-1, 3).astype(np.int64), normals, colors)

    def similarity(self, matrix: np.ndarray) -> "Mesh":
        """Return the mesh through a 4×4 similarity ``[[s·R, t], [0, 1]]`` (vertices ``s·R·v + t``,
        normals ``R·n``; faces flipped where ``det R < 0`` so they keep facing out; colours kept)."""
        m = np.asarray(matrix, dtype=np.float64)
        s = similarity_scale(m)
        if s is None:
            raise ValueError("expected a 4×4 similarity (a scaled rotation and a shift)")
        a = m[:3, :3]
        det = float(np.linalg.det(a))
        v = self.vertices @ a.T + m[:3, 3]
        n = None if self.normals is None else self.normals @ (a / s).T
        f = self.faces if det > 0 else self.faces[:, ::-1].copy()
        return Mesh(v, f, n, self.colors)

    def transformed(self, scale: float, offset: np.ndarray) -> "Mesh":
        """Return the mesh with vertices ``v·scale + offset`` (normals unchanged for scale > 0;
        colours kept)."""
        return Mesh(self.vertices * scale + offset, self.faces, self.normals, self.colors)

    def to_pyvista(self):
        """Return a ``pyvista.PolyData`` of the mesh (imports pyvista)."""
        import pyvista as pv

        faces = np.hstack([np.full((self.n_faces, 1), 3, dtype=np.int64), self.faces]).reshape(-1)
        poly = pv.PolyData(self.vertices.astype(np.float64), faces)
        if self.normals is not None:
            poly.point_data["Normals"] = self.normals.astype(np.float32)
        return poly

    def save_ply(self, path: str | os.PathLike) -> Path:
        """Write a binary little-endian PLY (vertices; normals ``nx ny nz`` float and colours
        ``red green blue`` uchar if any; faces) atomically."""
        path = Path(path)
        header = ["ply", "format binary_little_endian 1.0", f"element vertex {self.n_vertices}",
                  "property float x", "property float y", "property float z"]
        fields: list[tuple[str, str, tuple[int]]] = [("xyz", "<f4", (3,))]
        if self.normals is not None:
            header += ["property float nx", "property float ny", "property float nz"]
            fields.append(("n", "<f4", (3,)))
        colors = _as_colors(self.colors, self.n_vertices) if self.colors is not None else None
        if colors is not None:
            header += ["property uchar red", "property uchar green", "property uchar blue"]
            fields.append(("rgb", "u1", (3,)))
        header += [f"element face {self.n_faces}", "property list uchar int vertex_indices", "end_header"]
        vert = np.empty(self.n_vertices, dtype=fields)  # packed: PLY rows have no padding
        vert["xyz"] = self.vertices
        if self.normals is not None:
            vert["n"] = self.normals
        if colors is not None:
            vert["rgb"] = colors
        face = np.empty(self.n_faces, dtype=[("n", "u1"), ("idx", "<i4", (3,))])
        face["n"], face["idx"] = 3, self.faces
        blob = ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()
        with atomic_file(path) as f:
            f.write(blob)
        return path


def _as_colors(colors: np.ndarray, n_vertices: int) -> np.ndarray:
    """Return ``colors`` as a (V, 3) uint8 array; integers in [0, 255] of another dtype are cast.
    Raise ValueError for another shape, fractional or out-of-range values."""
    c = np.asarray(colors)
    if c.shape != (n_vertices, 3):
        raise ValueError(f"mesh colours must be (V, 3) = ({n_vertices}, 3) RGB, got shape {c.shape}")
    if c.dtype == np.uint8:
        return c
    if not np.issubdtype(c.dtype, np.integer) or (c.size and (c.min() < 0 or c.max() > 255)):
        raise ValueError(f"mesh colours must be uint8 RGB (integers 0-255), got {c.dtype} "
                         f"in [{c.min() if c.size else 0}, {c.max() if c.size else 0}]")
    return c.astype(np.uint8)


# point-data arrays pyvista's readers give vertex colours under (PLY: "RGB" or "RGBA")
COLOR_ARRAYS = ("RGB", "RGBA", "Colors", "colors")


def _colors_of(poly, path: Path) -> np.ndarray | None:
    """The vertex colours (V, 3) uint8 a pyvista mesh carries, if any (alpha dropped; float
    colours in [0, 1] scaled to 0-255)."""
    for name in COLOR_ARRAYS:
        if name not in poly.point_data:
            continue
        c = np.asarray(poly.point_data[name])
        if c.ndim != 2 or c.shape[1] not in (3, 4) or len(c) != poly.n_points:
            continue
        c = c[:, :3]
        if np.issubdtype(c.dtype, np.floating):
            if not np.isfinite(c).all():
                raise ValueError(f"{path}: the mesh has NaN or Inf vertex colours")
            scale = 255.0 if c.max(initial=0.0) <= 1.0 else 1.0
            c = np.rint(np.clip(c * scale, 0, 255))
        return np.clip(c, 0, 255).astype(np.uint8)
    return None


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a triangle mesh (.ply, .obj, .stl, .vtk, .vtp, .off via pyvista); polygons are
    triangulated, vertex colours (a PLY's ``red green blue``) kept. Raise ValueError naming the
    file when it cannot be read or has no faces."""
    import pyvista as pv

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: mesh file not found")
    try:
        poly = pv.read(str(path))
    except Exception as e:  # pyvista raises a variety of errors for bad files
        raise ValueError(f"{path}: cannot read mesh ({e})") from e
    if not isinstance(poly, pv.PolyData):
        poly = poly.extract_surface()
    poly = poly.triangulate()
    if poly.n_cells == 0 or poly.n_points < 3:
        raise ValueError(f"{path}: the mesh has no triangles")
    faces = poly.faces.reshape(-1, 4)[:, 1:].astype(np.int64)
    verts = np.asarray(poly.points, dtype=np.float64)
    if not np.isfinite(verts).all():
        raise ValueError(f"{path}: the mesh has NaN or Inf vertex coordinates")
    return Mesh(verts, faces, colors=_colors_of(poly, path))


def point_to_mesh_distance(points: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Return the exact unsigned distance (N,) from each point to the closest point of the mesh's
    triangles (VTK's implicit poly-data distance)."""
    import pyvista as pv

    if len(points) == 0:
        return np.zeros(0)
    cloud = pv.PolyData(np.asarray(points, dtype=np.float64))
    d = cloud.compute_implicit_distance(mesh.to_pyvista())["implicit_distance"]
    return np.abs(np.asarray(d, dtype=np.float64))
