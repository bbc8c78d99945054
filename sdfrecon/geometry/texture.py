"""A textured mesh from a colour field: a UV atlas by xatlas, each texel's surface point found by
rasterising the atlas, the colour baked there, and the result written as OBJ + MTL + PNG and as
GLB with the texture embedded (trimesh).

Texture coordinates follow glTF/OBJ as trimesh reads them: u to the right, v up, (0, 0) the
image's bottom-left corner; texel (row r, column c) of an ``S × S`` image has its centre at
``u = (c + ½)/S``, ``v = 1 − (r + ½)/S``."""
from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from sdfrecon.records.atomic import atomic_file


@dataclass
class UVMesh:
    """A mesh cut along its atlas seams: ``vertices`` (V', 3), ``faces`` (F, 3) into them, ``uv``
    (V', 2) in [0, 1], and ``source`` (V',) the index of each vertex in the mesh it came from
    (to carry normals or colours over)."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    source: np.ndarray


def uv_atlas(vertices: np.ndarray, faces: np.ndarray, size: int, padding: int = 2) -> UVMesh:
    """A UV atlas of the mesh (``vertices`` (V, 3), ``faces`` (F, 3)) by xatlas, its charts packed
    into a ``size`` × ``size`` texture ``padding`` texels apart (seams cut: a vertex on a seam is
    one vertex per chart)."""
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(np.ascontiguousarray(vertices, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = int(size)
    pack.padding = int(padding)
    pack.bilinear = True
    atlas.generate(pack_options=pack)
    vmapping, indices, uvs = atlas[0]
    return UVMesh(np.asarray(vertices, dtype=np.float64)[vmapping], indices.astype(np.int64),
                  np.clip(uvs.astype(np.float64), 0.0, 1.0), vmapping.astype(np.int64))


def rasterize_uv(uv: np.ndarray, faces: np.ndarray, size: int, chunk: int = 1 << 20
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The texels of a ``size`` × ``size`` image whose centre lies in a UV triangle: (row, col)
    indices (T,) each, the face (T,) and barycentric coordinates (T, 3) of the centre in it. A
    texel in two triangles (on a shared edge) is given once. Vectorised over each face's texel
    bounding box, ``chunk`` candidate texels at a time."""
    px = np.stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5], 1)  # (col, row) of texel centres
    tri = px[faces]                                                            # (F, 3, 2)
    lo = np.clip(np.floor(tri.min(1)).astype(np.int64), 0, size - 1)
    hi = np.clip(np.ceil(tri.max(1)).astype(np.int64), 0, size - 1)
    w = hi[:, 0] - lo[:, 0] + 1
    h = hi[:, 1] - lo[:, 1] + 1
    counts = w * h
    rows, cols, fids, bary = [], [], [], []
    starts = np.concatenate([[0], np.cumsum(counts)])
    f0 = 0
    while f0 < len(faces):
        f1 = int(np.searchsorted(starts, starts[f0] + chunk, side="right")) - 1
        f1 = max(f1, f0 + 1)
        f = np.repeat(np.arange(f0, f1), counts[f0:f1])
        k = np.arange(len(f)) - np.repeat(starts[f0:f1] - starts[f0], counts[f0:f1])
        c = lo[f, 0] + k % w[f]
        r = lo[f, 1] + k // w[f]
        a, b, e = tri[f, 0], tri[f, 1], tri[f, 2]
        v0, v1 = b - a, e - a
        p = np.stack([c, r], 1).astype(np.float64) - a
        den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        l1 = (p[:, 0] * v1[:, 1] - v1[:, 0] * p[:, 1]) / den
        l2 = (v0[:, 0] * p[:, 1] - p[:, 0] * v0[:, 1]) / den
        l0 = 1.0 - l1 - l2
        eps = -1e-9
        inside = ok & (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
        rows.append(r[inside])
        cols.append(c[inside])
        fids.append(f[inside])
        bary.append(np.stack([l0, l1, l2], 1)[inside])
        f0 = f1
    r, c, f, bc = (np.concatenate(x) for x in (rows, cols, fids, bary))
    _, first = np.unique(r * size + c, return_index=True)
    return r[first], c[first], f[first], np.clip(bc[first], 0.0, 1.0)


def bake_texture(m: UVMesh, normals: np.ndarray, size: int,
                 color_at: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Bake a ``size`` × ``size`` RGB texture (uint8) for ``m``: each covered texel's surface point
    (its barycentric point on the 3-D triangle) and unit normal (the vertex ``normals`` (V', 3)
    interpolated) go to ``color_at(points (T, 3), normals (T, 3)) -> uint8 (T, 3)``; texels no
    triangle covers take the colour of the nearest covered one, so filtering and mipmaps at chart
    edges blend in the chart's own colour. Returns (image (size, size, 3), covered (size, size)
    bool)."""
    from scipy import ndimage

    r, c, f, bc = rasterize_uv(m.uv, m.faces, size)
    tri = m.faces[f]
    pts = (m.vertices[tri] * bc[..., None]).sum(1)
    nrm = (normals[tri] * bc[..., None]).sum(1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    img = np.zeros((size, size, 3), dtype=np.uint8)
    covered = np.zeros((size, size), dtype=bool)
    if len(r):
        img[r, c] = color_at(pts, nrm)
        covered[r, c] = True
        _, (ir, ic) = ndimage.distance_transform_edt(~covered, return_indices=True)
        img = img[ir, ic]
    return img, covered


def textured_trimesh(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, image: np.ndarray,
                     normals: np.ndarray | None = None):
    """A ``trimesh.Trimesh`` with ``TextureVisuals`` (``uv`` (V, 2), ``image`` (S, S, 3) uint8),
    its vertices and faces as given (not merged: seams keep their two UVs). The material is a
    glTF PBR one with a white base colour factor, no metal, fully rough: the texture is the
    colour as baked (trimesh's default material would multiply it by 0.4 grey in a GLB)."""
    import trimesh
    from PIL import Image

    mat = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(image), baseColorFactor=[255] * 4,
                                              metallicFactor=0.0, roughnessFactor=1.0)
    visual = trimesh.visual.TextureVisuals(uv=uv, material=mat)
    return trimesh.Trimesh(vertices=vertices, faces=faces, vertex_normals=normals, visual=visual, process=False)


def write_textured(mesh, out_dir: str | os.PathLike, stem: str = "textured") -> dict[str, Path]:
    """Write textured ``mesh`` (:func:`textured_trimesh`) into ``out_dir`` as ``<stem>.glb`` (the
    texture embedded) and ``<stem>.obj`` + ``<stem>.mtl`` + ``<stem>.png``, each file atomically;
    returns the paths by kind (``glb``, ``obj``, ``mtl``, ``png``)."""
    from PIL import Image
    from trimesh.exchange.obj import export_obj

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"glb": out / f"{stem}.glb", "obj": out / f"{stem}.obj", "mtl": out / f"{stem}.mtl",
             "png": out / f"{stem}.png"}
    with atomic_file(paths["glb"]) as fh:
        fh.write(mesh.export(file_type="glb"))
    text, files = export_obj(mesh, include_normals=mesh.vertex_normals is not None, include_texture=True,
                             return_texture=True, mtl_name=paths["mtl"].name)
    # trimesh names the image after the material; the MTL is rewritten to name ours, and to
    # leave out the specular highlight trimesh writes by default (the baked colour has its shading)
    mtl = files.pop(paths["mtl"].name).decode("utf-8")
    for name in files:
        mtl = mtl.replace(name, paths["png"].name)
    mtl = "\n".join("Ks 0.00000000 0.00000000 0.00000000" if line.startswith("Ks ") else line
                     for line in mtl.splitlines()) + "\n"
    with atomic_file(paths["obj"]) as fh:
        fh.write(text.encode("utf-8"))
    with atomic_file(paths["mtl"]) as fh:
        fh.write(mtl.encode("utf-8"))
    buf = io.BytesIO()
    mesh.visual.material.baseColorTexture.convert("RGB").save(buf, format="PNG")
    with atomic_file(paths["png"]) as fh:
        fh.write(buf.getvalue())
    return paths
