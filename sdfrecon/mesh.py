"""Triangle meshes: a small NumPy container with PLY output, sampling and connectivity.

Kept free of torch so that meshing, metrics and the service can share it. Coordinates are
whatever the producer says (marching cubes returns the network's normalised coordinates; tasks
map them back to the input's original coordinates before saving).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdfrecon.runs import atomic_file


@dataclass
class Mesh:
    """Vertices (V, 3) float64, triangles (F, 3) int64, optional unit vertex normals (V, 3)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None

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
        """Length of the axis-aligned bounding box's diagonal."""
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))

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
        return Mesh(self.vertices[used], inv.reshape(-1, 3).astype(np.int64), normals)

    def transformed(self, scale: float, offset: np.ndarray) -> "Mesh":
        """Return the mesh with vertices ``v·scale + offset`` (normals unchanged for scale > 0)."""
        return Mesh(self.vertices * scale + offset, self.faces, self.normals)

    def to_pyvista(self):
        """Return a ``pyvista.PolyData`` of the mesh (imports pyvista)."""
        import pyvista as pv

        faces = np.hstack([np.full((self.n_faces, 1), 3, dtype=np.int64), self.faces]).reshape(-1)
        poly = pv.PolyData(self.vertices.astype(np.float64), faces)
        if self.normals is not None:
            poly.point_data["Normals"] = self.normals.astype(np.float32)
        return poly

    def save_ply(self, path: str | os.PathLike) -> Path:
        """Write a binary little-endian PLY (vertices, normals if any, faces) atomically."""
        path = Path(path)
        has_n = self.normals is not None
        header = ["ply", "format binary_little_endian 1.0", f"element vertex {self.n_vertices}",
                  "property float x", "property float y", "property float z"]
        if has_n:
            header += ["property float nx", "property float ny", "property float nz"]
        header += [f"element face {self.n_faces}", "property list uchar int vertex_indices", "end_header"]
        vert = self.vertices.astype("<f4")
        if has_n:
            vert = np.hstack([vert, self.normals.astype("<f4")])
        face = np.empty(self.n_faces, dtype=[("n", "u1"), ("idx", "<i4", (3,))])
        face["n"], face["idx"] = 3, self.faces
        blob = ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()
        with atomic_file(path) as f:
            f.write(blob)
        return path


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a triangle mesh (.ply, .obj, .stl, .vtk, .vtp, .off via pyvista); polygons are
    triangulated. Raise ValueError naming the file when it cannot be read or has no faces."""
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
    return Mesh(verts, faces)


def point_to_mesh_distance(points: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Return the exact unsigned distance (N,) from each point to the closest point of the mesh's
    triangles (VTK's implicit poly-data distance)."""
    import pyvista as pv

    if len(points) == 0:
        return np.zeros(0)
    cloud = pv.PolyData(np.asarray(points, dtype=np.float64))
    d = cloud.compute_implicit_distance(mesh.to_pyvista())["implicit_distance"]
    return np.abs(np.asarray(d, dtype=np.float64))
