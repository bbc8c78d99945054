"""Geometry metrics of a reconstructed mesh against ground truth (mesh, analytic SDF or points).

Definitions (P: points sampled on the predicted mesh; G: ground-truth surface points):

* accuracy ``d(P → GT)``: exact distance to the ground-truth mesh, |SDF| for an analytic scene,
  else the nearest ground-truth point; completeness ``d(G → prediction)``: exact distance to the
  predicted mesh.
* Chamfer-L1 = (mean accuracy + mean completeness) / 2; Chamfer-L2 likewise with squares.
* F-score at τ = 2PR/(P+R), precision P = share of accuracy < τ, recall R = share of
  completeness < τ; τ = ``tau_frac`` × the ground truth's bounding-box diagonal (default 1%);
  also at a fixed 0.5 % of the diagonal (``precision_05``, ``recall_05``, ``fscore_05``, from the
  same distances), a finer test of thin parts and sharp edges.
* normal consistency: mean |cos| between predicted and nearest ground-truth normals, both ways.
* held-out distance: mean exact distance from held-out points to the predicted mesh.
* surface bias (analytic scenes): mean *signed* exact SDF over P; > 0 the reconstruction is
  inflated (lies outside the true surface), < 0 shrunk.

Every distance is reported in absolute units and as ``*_frac``, a fraction of the diagonal.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from sdfrecon.geometry.mesh import Mesh, point_to_mesh_distance

TAU_05_FRAC = 0.005  # the second F-score's threshold: 0.5 % of the diagonal


def surface_metrics(pred: Mesh, *, gt_points: np.ndarray, diagonal: float,
                    gt_normals: np.ndarray | None = None, gt_mesh: Mesh | None = None,
                    gt_sdf: Callable[[np.ndarray], np.ndarray] | None = None,
                    held_out: np.ndarray | None = None, tau_frac: float = 0.01,
                    n_samples: int = 50000, seed: int = 0) -> dict[str, float]:
    """Return the metrics above for mesh ``pred`` (all inputs in the same coordinates)."""
    rng = np.random.default_rng(seed)
    out: dict[str, float] = {"diagonal": float(diagonal), "tau": float(tau_frac * diagonal),
                             "components": float(pred.n_components()),
                             "vertices": float(pred.n_vertices), "faces": float(pred.n_faces)}
    p, pn = pred.sample(n_samples, rng)
    if gt_mesh is not None:
        acc = point_to_mesh_distance(p, gt_mesh)
    elif gt_sdf is not None:
        signed = np.asarray(gt_sdf(p), dtype=np.float64).reshape(-1)
        acc = np.abs(signed)
        # the mean signed distance of the predicted surface under the exact SDF: > 0 the mesh lies
        # outside the true surface (inflated), < 0 inside (shrunk) -- the bias a density may leave
        out["surface_bias"] = float(signed.mean())
    else:
        acc, _ = cKDTree(gt_points).query(p, workers=-1)
    g = gt_points
    comp = point_to_mesh_distance(g, pred)
    tau = tau_frac * diagonal
    prec, rec = float((acc < tau).mean()), float((comp < tau).mean())
    out.update(accuracy=float(acc.mean()), completeness=float(comp.mean()),
               chamfer_l1=float(0.5 * (acc.mean() + comp.mean())),
               chamfer_l2=float(0.5 * ((acc ** 2).mean() + (comp ** 2).mean())),
               precision=prec, recall=rec,
               fscore=0.0 if prec + rec == 0 else 2 * prec * rec / (prec + rec))
    tau05 = TAU_05_FRAC * diagonal
    p05, r05 = float((acc < tau05).mean()), float((comp < tau05).mean())
    out.update(tau_05=float(tau05), precision_05=p05, recall_05=r05,
               fscore_05=0.0 if p05 + r05 == 0 else 2 * p05 * r05 / (p05 + r05))
    if gt_normals is not None:
        tree_g = cKDTree(g)
        _, ig = tree_g.query(p, workers=-1)
        c1 = np.abs((pn * gt_normals[ig]).sum(1))
        _, ip = cKDTree(p).query(g, workers=-1)
        c2 = np.abs((gt_normals * pn[ip]).sum(1))
        out["normal_consistency"] = float(0.5 * (c1.mean() + c2.mean()))
    if held_out is not None:
        h = comp if held_out is gt_points else point_to_mesh_distance(held_out, pred)
        out["held_out_distance"] = float(h.mean())
        out["held_out_distance_median"] = float(np.median(h))
    for k in ("accuracy", "completeness", "chamfer_l1", "held_out_distance", "held_out_distance_median",
              "surface_bias"):
        if k in out:
            out[f"{k}_frac"] = out[k] / diagonal
    out["chamfer_l2_frac"] = out["chamfer_l2"] / diagonal ** 2
    return out


# -- image metrics -------------------------------------------------------------------------------

def psnr(pred, gt, max_value: float = 1.0) -> float:
    """Return the peak signal-to-noise ratio (dB) of images ``pred`` and ``gt`` (same shape,
    values in [0, ``max_value``]; tensors or arrays): ``10·log10(max² / MSE)``; +inf if equal."""
    import torch

    a, b = torch.as_tensor(pred, dtype=torch.float64), torch.as_tensor(gt, dtype=torch.float64)
    if a.shape != b.shape:
        raise ValueError(f"psnr: shapes differ, {tuple(a.shape)} vs {tuple(b.shape)}")
    mse = float(((a - b) ** 2).mean())
    return float("inf") if mse == 0 else 10.0 * float(np.log10(max_value ** 2 / mse))


def ssim(pred, gt, max_value: float = 1.0, window: int = 11, sigma: float = 1.5) -> float:
    """Return the mean structural similarity (Wang et al., 2004) of two (H, W, C) or (H, W) images
    with values in [0, ``max_value``]: an 11×11 Gaussian window (σ = 1.5), K1 = 0.01, K2 = 0.03,
    computed per channel over the 'valid' region (no padding) and averaged. 1 for equal images."""
    import torch
    import torch.nn.functional as F

    a, b = torch.as_tensor(pred, dtype=torch.float64), torch.as_tensor(gt, dtype=torch.float64)
    if a.shape != b.shape:
        raise ValueError(f"ssim: shapes differ, {tuple(a.shape)} vs {tuple(b.shape)}")
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    if a.shape[0] < window or a.shape[1] < window:
        raise ValueError(f"ssim: images of {tuple(a.shape[:2])} are smaller than the {window}² window")
    x, y = a.permute(2, 0, 1)[:, None], b.permute(2, 0, 1)[:, None]  # (C, 1, H, W)
    g = torch.exp(-((torch.arange(window, dtype=torch.float64) - (window - 1) / 2) ** 2) / (2 * sigma ** 2))
    g = g / g.sum()
    k = (g[:, None] * g[None, :])[None, None]
    blur = lambda z: F.conv2d(z, k)  # noqa: E731
    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx ** 2, blur(y * y) - my ** 2, blur(x * y) - mx * my
    c1, c2 = (0.01 * max_value) ** 2, (0.03 * max_value) ** 2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (sxx + syy + c2))
    return float(s.mean())
