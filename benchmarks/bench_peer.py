"""sdfrecon against a third-party system on the same CPU: nerfstudio (issue 32).

The same lego scene as ``make bench-volsdf`` (NeRF-synthetic, 128×128, the 90 training views; the
10 held-out frames 0, 10, …, 90), the same machine, one process at a time:

- **sdfrecon**: the default recipe (``task=fit_images dataset=lego``), evaluated by the task at the
  marks (``bench_volsdf.run_case``; evaluation excluded from training time).
- **nerfstudio** (PyPI ``nerfstudio``, pinned in ``benchmarks/peer/requirements.txt``), in its own
  virtual environment ``.peer-venv`` that this script makes (it is not a project dependency), on the
  CPU as its maintainers document it (``--machine.device-type cpu``, the torch implementation of
  the hash encoding): each peer of ``benchmarks/peer/nerfstudio_run.py`` (``nerfacto``: nerfstudio's
  own Blender recipe; ``nerfacto-cpu``: the same with 1,024 rays a step and the single-process data
  manager; ``nerfacto-cpu-noembed``: that without the per-image appearance embedding; ``neus-facto``), trained by nerfstudio's own loop on the same training views written
  in the Blender layout (``write_nerf_synthetic``: the straight colour and alpha of the views sdfrecon
  trains on; nerfstudio composites them on white as sdfrecon does), its held-out renders at each mark
  written out and scored here by **sdfrecon's own PSNR/SSIM** against the very images sdfrecon's
  evaluation uses. A peer that cannot run says why: its error is the row.

Table: PSNR/SSIM at each mark (training seconds), and per peer the time-to-PSNR ratio: at each
mark, the peer's training time over the time sdfrecon takes to reach the PSNR the peer has then
(linear between sdfrecon's marks; "≥" where sdfrecon was already there at its first mark). Writes
JSON, a BENCHMARKS.md section, a PSNR-against-time plot and a picture of the held-out views.

    python benchmarks/bench_peer.py --seeds 0,1,2 --out benchmarks/results/peer.json --md benchmarks/BENCHMARKS.md   (make bench-peer)
    python benchmarks/bench_peer.py --peers nerfacto-cpu --marks 60,120 --no-sdfrecon        # a part
    python benchmarks/bench_peer.py --peers "" --seeds 1,2   # sdfrecon's seeds 1, 2 alone (seed 0 and the peers kept)
    python benchmarks/bench_peer.py --rescore      # score and write again from the renders kept in --work

sdfrecon runs once per training seed of ``--seeds`` (seed 0's run gives the ratios and pictures);
the table gives each seed, their mean at each mark (every run counted: a failed one at 0 dB where
it has no row) and how many runs reached 30 dB at the last mark.

Targets (issue 32, 2-core CPU): ahead of nerfacto at every mark from 120 s (PSNR), or the table says
by how much and why; held-out PSNR ≥ 30 dB at 600 s in the mean over the seeds; peak memory ≤ 4 GiB
(sdfrecon).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import cpu_model, fmt, machine_meta, verdict, write_md_section  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

PEERS = ("nerfacto", "nerfacto-cpu", "nerfacto-cpu-noembed", "neus-facto")
VENV = ROOT / ".peer-venv"
REQUIREMENTS = ROOT / "benchmarks/peer/requirements.txt"
DRIVER = ROOT / "benchmarks/peer/nerfstudio_run.py"
DEFAULT_WORK = ROOT / "runs/bench-peer"
MD_HEADING = "## Against nerfstudio on the same CPU (`make bench-peer`, issue 32)"
TARGETS = {
    "ahead": "sdfrecon's held-out PSNR ahead of nerfacto at every mark from 120 s, or the table says by how much and why",
    "memory": "sdfrecon's peak memory ≤ 4 GiB",
    "psnr": "sdfrecon's held-out PSNR ≥ 30 dB at 600 s, in the mean over its seeds (failed runs counted)",
}
PSNR_TARGET = 30.0  # dB at 600 s (issue 32)


# -- the peer's environment ----------------------------------------------------------------------

def requirements_hash() -> str:
    return hashlib.sha256(REQUIREMENTS.read_bytes()).hexdigest()[:16]


def ensure_venv(venv: Path = VENV) -> Path:
    """The peer's Python: ``venv`` made from the pinned requirements, once (a marker holds their
    hash, so a changed pin makes it again). pip takes torch 2.14.1 and torchvision 0.29.1 from this
    machine's disk; the rest comes from PyPI."""
    py = venv / "bin" / "python"
    marker = venv / "requirements.sha256"
    if py.is_file() and marker.is_file() and marker.read_text().strip() == requirements_hash():
        return py
    print(f"making the peer's environment {venv} (several GB, a few minutes) ...", file=sys.stderr, flush=True)
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", "-r", str(REQUIREMENTS)], check=True)
    marker.write_text(requirements_hash() + "\n")
    return py


def peer_versions(py: Path) -> dict:
    out = subprocess.run([str(py), "-c", "import importlib.metadata as m, json; print(json.dumps("
                          "{p: m.version(p) for p in ('nerfstudio', 'torch', 'torchvision', 'nerfacc')}))"],
                         capture_output=True, text=True)
    return json.loads(out.stdout) if out.returncode == 0 else {"error": out.stderr.strip()[-300:]}


# -- the scene ------------------------------------------------------------------------------------

def lego(size: int = 128):
    """sdfrecon's lego as its fit sees it (``dataset=lego``: 90 training views, 10 held out)."""
    from sdfrecon.data.nerf_synthetic import load_nerf_synthetic

    return load_nerf_synthetic(ROOT / "../shared/data/lego", size=size)


def write_scene(ds, root: Path) -> Path:
    """``ds`` in the Blender layout for nerfstudio: its training views in ``transforms_train.json``,
    the held-out ones in ``transforms_test.json`` and (nerfstudio evaluates on ``val``) in
    ``transforms_val.json``, in the held-out order."""
    from sdfrecon.data.nerf_synthetic import write_nerf_synthetic

    if root.exists():
        shutil.rmtree(root)
    write_nerf_synthetic(root, ds, test=ds.holdout)
    shutil.copy(root / "transforms_test.json", root / "transforms_val.json")
    return root


# -- runs -----------------------------------------------------------------------------------------

def run_peer(py: Path, peer: str, scene: Path, marks: list[float], work: Path, timeout: float) -> dict:
    """Train ``peer`` to the last mark in its own process; its progress.json (marks, error)."""
    out = work / peer
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    log = out / "log.txt"
    t0 = time.time()
    cmd = [str(py), str(DRIVER), "--data", str(scene), "--peer", peer, "--out", str(out),
           "--marks", ",".join(f"{m:g}" for m in marks)]
    print(f"  {peer}: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    with open(log, "w") as f:
        try:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            rc = None
    prog = json.loads((out / "progress.json").read_text()) if (out / "progress.json").is_file() else {}
    prog.setdefault("status", "failed")
    if rc is None:
        prog.update(status="failed", error=f"timed out after {timeout:.0f} s")
    elif rc != 0 and "error" not in prog:
        prog["error"] = f"exit status {rc}: " + log.read_text()[-500:]
    prog["wall_s"] = time.time() - t0
    prog.pop("traceback", None)
    return prog


def score_peer(prog: dict, out: Path, gt: np.ndarray) -> list[dict]:
    """sdfrecon's PSNR/SSIM of each mark's renders (``out/mark_*.npz``) against ``gt`` (N, H, W, 3)."""
    from sdfrecon.evaluation.metrics import psnr, ssim

    rows = []
    for m in prog.get("marks", []):
        rgb = np.load(out / m["file"])["rgb"]
        if rgb.shape != gt.shape:
            raise ValueError(f"{out / m['file']}: renders of {rgb.shape}, the held-out views are {gt.shape}")
        rows.append({"mark": m["mark"], "seconds": m["seconds"], "steps": m["step"],
                     "psnr": float(np.mean([psnr(rgb[i], gt[i]) for i in range(len(gt))])),
                     "ssim": float(np.mean([ssim(rgb[i], gt[i]) for i in range(len(gt))])),
                     "render_s": m["render_s"], "peak_rss_mib": m["peak_rss_mib"]})
    return rows


def run_sdfrecon(marks: list[float], work: Path, seed: int = 0) -> list[dict]:
    """sdfrecon's default on lego with training seed ``seed`` (cfg ``seed=``), evaluated by its task
    at ``marks``; its final evaluation's strips (``case/eval/<view>.png``: truth | render | depth |
    normal) kept in ``work``."""
    from bench_volsdf import DATASETS, SETTINGS, run_case

    if work.exists():
        shutil.rmtree(work)
    rows = run_case(SETTINGS["default"] + DATASETS["lego"] + [f"seed={seed}"], marks,
                    geometry=False, resolution=128, n_eval_views=None, work=work)
    return [{"mark": m, **r} for m, r in zip(marks, rows)]


def sdfrecon_runs(old: dict) -> dict[str, dict]:
    """The sdfrecon runs of an earlier ``--out``, by seed (as text, JSON's keys): ``{"rows",
    "measured"}``. A file from before ``--seeds`` has one run, its ``sdfrecon`` rows: seed 0."""
    runs = dict(old.get("sdfrecon_runs") or {})
    if not runs and old.get("sdfrecon"):
        runs["0"] = {"rows": old["sdfrecon"], "measured": old.get("meta", {}).get("time", "")}
    return runs


def seed_stats(runs: dict[str, dict], marks: list[float], target: float = PSNR_TARGET) -> dict:
    """Over the seeds' runs: per mark the mean, lowest and highest PSNR of the runs, and at the last
    mark how many completed runs reached ``target`` dB (the success rate's numerator). Every run is
    counted: a collapsed one with the PSNR it measured, one that failed before a mark with 0 dB
    there (``complete`` False: the mean is a floor, not hidden)."""
    out = {"seeds": sorted(runs, key=int), "marks": [], "target_db": target}
    for m in marks:
        vals, complete = [], True
        for k in out["seeds"]:
            r = next((x for x in runs[k]["rows"] if x["mark"] == m), None)
            ok = r is not None and r.get("psnr") is not None
            complete &= ok
            vals.append(float(r["psnr"]) if ok else 0.0)
        out["marks"].append({"mark": m, "n": len(vals), "complete": complete,
                             "mean_psnr": float(np.mean(vals)) if vals else None,
                             "min_psnr": min(vals, default=None), "max_psnr": max(vals, default=None)})
    last = out["marks"][-1] if out["marks"] else None
    out["reached"] = None if last is None else sum(
        1 for k in out["seeds"]
        if any(x["mark"] == last["mark"] and x.get("status", "completed") == "completed"
               and (x.get("psnr") or 0.0) >= target for x in runs[k]["rows"]))
    out["target_met"] = None if last is None else bool(last["mean_psnr"] >= target)
    return out


# -- summary --------------------------------------------------------------------------------------

def summarize(sdf: list[dict], peers: dict[str, dict]) -> dict:
    """Per peer and mark: the PSNR gap (sdfrecon − peer) and the time-to-PSNR ratio."""
    from bench_volsdf import time_to_reach

    curve = [{"seconds": r["seconds"], "psnr": r["psnr"]} for r in sdf]
    by_mark = {r["mark"]: r for r in sdf}
    out = {}
    for name, p in peers.items():
        rows = []
        for r in p.get("rows", []):
            mine = by_mark.get(r["mark"])
            t = time_to_reach(curve, r["psnr"]) if curve else None
            first = curve[0]["seconds"] if curve else None
            rows.append({"mark": r["mark"], "peer_psnr": r["psnr"], "sdfrecon_psnr": mine and mine["psnr"],
                         "gap_db": None if mine is None else mine["psnr"] - r["psnr"],
                         "sdfrecon_seconds_to_peer_psnr": t, "at_least": t is not None and t == first,
                         "speedup": None if not t else r["seconds"] / t})
        later = [x for x in rows if x["mark"] >= 120 and x["gap_db"] is not None]
        out[name] = {"status": p.get("status"), "error": p.get("error"), "rows": rows,
                     "ahead_from_120": (all(x["gap_db"] > 0 for x in later) if later else None)}
    return out


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    series = [("sdfrecon (default)", data.get("sdfrecon", []))] + [
        (f"nerfstudio {k}", v.get("rows", [])) for k, v in ordered(data.get("peers", {}))]
    for label, rows in series:
        if rows:
            ax.plot([r["seconds"] for r in rows], [r["psnr"] for r in rows], "o-", label=label)
    ax.set_xscale("log")
    ax.set_xlabel("training time (s)")
    ax.set_ylabel("held-out PSNR (dB)")
    ax.set_title(f"lego 128², {data['meta'].get('cpu', '')}, 2 cores")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def picture(data: dict, ds, work: Path, path: Path, views=(0, 5)) -> list[str]:
    """The held-out views ``views`` at the last mark, a row each: the truth, sdfrecon (its final
    evaluation's strip), each peer that rendered; returns the names of the columns after the truth."""
    from PIL import Image

    last = max(data["marks"])
    gt = ds.images[ds.holdout].numpy()
    w = gt.shape[2]
    tiles, names = [], []
    for v in views:
        row, names = [gt[v]], []
        strip = work / "sdfrecon" / "case" / "eval" / f"{ds.names[ds.holdout[v]]}.png"
        if strip.is_file():
            row.append(np.asarray(Image.open(strip).convert("RGB"))[:, w:2 * w] / 255.0)
            names.append("sdfrecon")
        for k, _ in ordered(data.get("peers", {})):
            f = work / k / f"mark_{last:g}.npz"
            if f.is_file():
                row.append(np.load(f)["rgb"][v])
                names.append(f"nerfstudio {k}")
        tiles.append(np.concatenate([(np.clip(t, 0, 1) * 255 + 0.5).astype(np.uint8) for t in row], axis=1))
    Image.fromarray(np.concatenate(tiles, axis=0)).save(path)
    return names


def ordered(peers: dict) -> list[tuple[str, dict]]:
    """``peers`` in the order of :data:`PEERS` (those it does not know last)."""
    return sorted(peers.items(), key=lambda kv: PEERS.index(kv[0]) if kv[0] in PEERS else len(PEERS))


def section(data: dict | None, prefix: str = "results") -> list[str]:
    """The BENCHMARKS.md section of ``data`` ("not yet run" without it); pictures under ``prefix``
    (the results folder relative to the markdown file)."""
    lines = [MD_HEADING, "",
             "The same lego 128² (90 training views, the 10 held-out frames) on the same machine, one process at a "
             "time: sdfrecon's default recipe, and nerfstudio in its own pinned environment (`.peer-venv`, "
             "`benchmarks/peer/requirements.txt`, made by the benchmark; not a project dependency) on the CPU as its "
             "maintainers document it (`--machine.device-type cpu`, the torch hash encoding), trained by its own loop "
             "on the same views written in the Blender layout. Every render is scored by sdfrecon's own PSNR/SSIM "
             "against the same images. Peers: `nerfacto` is nerfstudio's own Blender recipe "
             "(`launch_train_blender.sh`: white background, uniform proposal start, near/far 2–6, no camera "
             "optimisation, no scene contraction; 4,096 rays a step, its parallel data manager); `nerfacto-cpu` is "
             "the same with 1,024 rays a step and the single-process data manager, sized from step timings on this "
             "CPU before any PSNR was seen; `nerfacto-cpu-noembed` is that without the per-image appearance "
             "embedding (`use_appearance_embedding=False`; the Blender views share one appearance), added after "
             "`nerfacto-cpu`'s renders came out grey: a test view gets a zero embedding, which the colour head had not "
             "learnt to do without in 682 steps; `neus-facto` with its defaults. Training time excludes set-up and the "
             "renders at each mark.", "",
             "    make bench-peer     # python benchmarks/bench_peer.py --seeds 0,1,2 --out benchmarks/results/peer.json "
             "--md benchmarks/BENCHMARKS.md", "",
             "Targets: " + "; ".join(TARGETS.values()) + ".", ""]
    if not data:
        return lines + ["Results: not yet run (`make bench-peer` writes `benchmarks/results/peer.json`).", ""]
    meta = data["meta"]
    lines += [f"{meta.get('time', '')}, CPU {meta.get('cpu', '')}, 2 cores; sdfrecon on torch "
             f"{meta.get('torch', '')}, nerfstudio {data.get('peer_versions', {}).get('nerfstudio', '—')} on torch "
             f"{data.get('peer_versions', {}).get('torch', '—')}.", ""]
    marks = data["marks"]
    lines += ["| system | " + " | ".join(f"{m:g} s" for m in marks) + " | steps at the last | peak memory GiB |",
              "|---|" + "---|" * len(marks) + "---|---|"]

    def cells(rows):
        by = {r["mark"]: r for r in rows}
        return [("—" if m not in by else f"{by[m]['psnr']:.2f} dB / {by[m]['ssim']:.3f}") for m in marks]

    sdf = data.get("sdfrecon", [])
    if sdf:
        # a run that failed or collapsed says so beside its rows (they are what it reached before)
        status = next((r["status"] for r in sdf if r.get("status", "completed") != "completed"), None)
        lines.append(f"| sdfrecon (default){f' ({status})' if status else ''} | " + " | ".join(cells(sdf))
                     + f" | {sdf[-1]['steps']} | {max(r['peak_rss_mib'] for r in sdf) / 1024:.2f} |")
    for k, v in ordered(data.get("peers", {})):
        rows = v.get("rows", [])
        if v.get("status") != "completed" and not rows:
            lines.append(f"| nerfstudio {k} | " + " | ".join("—" for _ in marks)
                         + f" | did not run | {fmt((v.get('peak_rss_mib') or 0) / 1024, '.2f')} |")
            continue
        failed = f" ({v.get('status')}: {v.get('error')})" if v.get("status") != "completed" else ""
        lines.append(f"| nerfstudio {k}{failed} | " + " | ".join(cells(rows)) + f" | {rows[-1]['steps']} | "
                     f"{max(r['peak_rss_mib'] for r in rows) / 1024:.2f} |")
    lines += ["", "PSNR dB / SSIM at each mark of training time.", ""]
    lines += seed_lines(data)
    when: dict[str, list[str]] = {}
    # sdfrecon's rows are seed 0's run, which a later --seeds invocation keeps with its own date
    sdf_when = ((data.get("sdfrecon_runs") or {}).get("0") or {}).get("measured") or meta.get("time", "")
    when.setdefault(sdf_when, []).append("sdfrecon")
    for k, v in ordered(data.get("peers", {})):
        when.setdefault(v.get("measured", meta.get("time", "")), []).append(k)
    if len(when) > 1:
        lines += ["Runs of this benchmark: " + "; ".join(f"{', '.join(ks)} at {t}" for t, ks in when.items())
                  + " (one process at a time, the same machine).", ""]
    rates = ([f"sdfrecon {sdf[-1]['steps'] / sdf[-1]['seconds']:.1f} steps/s (1,024 rays a step)"] if sdf else []) + [
        f"{k} {v['rows'][-1]['steps'] / v['rows'][-1]['seconds']:.2f} steps/s ({fmt(v.get('rays_per_batch'), ',')} rays)"
        for k, v in ordered(data.get("peers", {})) if v.get("rows")]
    summary = data.get("summary", {})
    behind = bool(summary) and all(r["gap_db"] is not None and r["gap_db"] > 0
                                   for s_ in summary.values() for r in s_["rows"])
    if rates:
        text = "Training steps a second at the last mark: " + "; ".join(rates) + "."
        if behind:  # the reasons, as measured here: the step rates above, the renders below
            text += (" Why nerfacto is behind here: on a CPU it runs nerfstudio's pure-torch field (the hash encoding "
                     "and MLPs that tiny-cuda-nn fuses on a GPU) on 400 samples a ray (256 and 96 through its two "
                     "proposal networks, 48 through the field), so a step of 1,024 rays costs several times sdfrecon's; "
                     "and in the few hundred steps 600 s allow, its colour has not formed (the renders below: grey, "
                     "then one flat colour without the embedding). nerfstudio's own issues report the torch "
                     "implementation well below tiny-cuda-nn's quality as well as slower (nerfstudio issues 1927, "
                     "2759). Its published Blender results come from 30,000 GPU steps.")
        lines += [text, ""]
    early = [r for r in sdf if r["mark"] < min(marks)]
    if early:
        lines += ["sdfrecon before the first mark (its time to a peer's PSNR is read off these): "
                  + ", ".join(f"{r['mark']:g} s {r['psnr']:.2f} dB ({r['steps']} steps)" for r in early) + ".", ""]
    for k, s in ordered(data.get("summary", {})):
        if s["status"] != "completed" and not s["rows"]:
            lines += [f"**{k} did not run:** {s.get('error')}", ""]
            continue
        lines += [f"sdfrecon against {k}:", "", "| mark | peer PSNR | sdfrecon PSNR | gap dB | sdfrecon reaches the peer's PSNR at | time ratio |",
                  "|---|---|---|---|---|---|"]
        for r in s["rows"]:
            t, x, bound = r["sdfrecon_seconds_to_peer_psnr"], r["speedup"], r["at_least"]
            reach = "—" if t is None else ("≤ " if bound else "") + f"{t:.0f} s"
            ratio = "—" if x is None else ("≥ " if bound else "") + f"{x:.1f}×"
            lines.append(f"| {r['mark']:g} s | {r['peer_psnr']:.2f} | {fmt(r['sdfrecon_psnr'], '.2f')} | "
                         f"{fmt(r['gap_db'], '+.2f')} | {reach} | {ratio} |")
        lines += ["", f"Ahead at every mark from 120 s: {'yes' if s['ahead_from_120'] else ('**no**' if s['ahead_from_120'] is False else '—')}.", ""]
    lines += [f"![PSNR against training time]({prefix}/peer.png)", ""]
    if data.get("picture"):
        lines += [f"Held-out frames 0 and 50 at {max(marks):g} s, left to right: the truth, "
                  + ", ".join(data["picture"]) + ":", "", f"![held-out views]({prefix}/peer_views.png)", ""]
    return lines


def seed_lines(data: dict) -> list[str]:
    """The table of sdfrecon's runs over training seeds (``--seeds``) and their mean, with the
    success rate at the last mark; nothing where only one seed ran."""
    runs, st = data.get("sdfrecon_runs") or {}, data.get("seed_stats")
    if len(runs) < 2 or not st:
        return []
    marks = [r["mark"] for r in st["marks"]]
    lines = [f"sdfrecon's default over {len(runs)} training seeds (`--seeds`; `seed=` of the recipe, each its own run, "
             "one at a time; a failed or collapsed run is counted in the mean):", "",
             "| seed | measured | " + " | ".join(f"{m:g} s" for m in marks) + " | steps at the last |",
             "|---|---|" + "---|" * len(marks) + "---|"]
    for k in st["seeds"]:
        by = {r["mark"]: r for r in runs[k]["rows"]}
        status = next((r["status"] for r in runs[k]["rows"] if r.get("status", "completed") != "completed"), None)
        cells = [fmt(by[m]["psnr"] if m in by else None, ".2f") for m in marks]
        last = by.get(marks[-1], {})
        lines.append(f"| {k}{f' ({status})' if status else ''} | {runs[k].get('measured', '')} | "
                     + " | ".join(cells) + f" | {fmt(last.get('steps'), ',')} |")
    lines.append(f"| **mean** ({len(runs)} runs) | | "
                 + " | ".join(f"**{r['mean_psnr']:.2f}**" + ("" if r["complete"] else " (a floor: a run failed)")
                              for r in st["marks"]) + " | |")
    lines.append("| lowest – highest | | " + " | ".join(f"{r['min_psnr']:.2f} – {r['max_psnr']:.2f}"
                                                       for r in st["marks"]) + " | |")
    lines += ["", f"At {marks[-1]:g} s: mean {st['marks'][-1]['mean_psnr']:.2f} dB over {len(runs)} runs "
              f"(target ≥ {st['target_db']:g} dB: {verdict(st['target_met'])}); {st['reached']} of {len(runs)} runs "
              f"reached {st['target_db']:g} dB on their own.", ""]
    return lines


def write_md(data: dict, md: Path) -> None:
    """Put :func:`section` into ``md`` in place of an earlier one, else at the end."""
    write_md_section(md, MD_HEADING, section(data))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--peers", default=",".join(PEERS))
    ap.add_argument("--marks", default="60,120,300,600")
    ap.add_argument("--sdfrecon-marks", default="5,10,15,30",
                    help="sdfrecon's evaluations before the first of --marks too (the time to a peer's PSNR)")
    ap.add_argument("--no-sdfrecon", action="store_true", help="keep sdfrecon's rows of --out (the peers alone)")
    ap.add_argument("--seeds", default="0",
                    help="sdfrecon's training seeds to run (comma-separated); runs of other seeds in --out are kept. "
                         "Seed 0's run gives the ratios and the pictures; the table gives each seed and their mean")
    ap.add_argument("--rescore", action="store_true", help="no training: score the renders kept in --work again")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/peer.json")
    ap.add_argument("--md", type=Path, default=None)
    ap.add_argument("--timeout", type=float, default=3600, help="seconds a peer's process may take in all")
    args = ap.parse_args()
    marks = sorted(float(m) for m in args.marks.split(","))
    peers = [p for p in args.peers.split(",") if p]
    bad = [p for p in peers if p not in PEERS]
    if bad:
        ap.error(f"--peers: unknown {bad} (known: {', '.join(PEERS)})")
    old = json.loads(args.out.read_text()) if args.out.is_file() else {}

    ds = lego()
    gt = ds.images[ds.holdout].numpy()
    try:
        seeds = sorted({int(x) for x in args.seeds.split(",") if x.strip()})
    except ValueError:
        ap.error(f"--seeds: {args.seeds!r} is not a comma-separated list of integers")
    data = {"meta": {**machine_meta("bench_peer", TARGETS), "cpu": cpu_model()}, "marks": marks,
            "sdfrecon": old.get("sdfrecon", []), "sdfrecon_runs": sdfrecon_runs(old), "peers": old.get("peers", {}),
            "peer_versions": old.get("peer_versions", {})}
    if not args.rescore:
        py = ensure_venv()
        data["peer_versions"] = peer_versions(py)
        scene = write_scene(ds, args.work / "lego128")
        if not args.no_sdfrecon:
            # first: its peak memory is the largest of this process's children so far (getrusage)
            extra = [float(m) for m in args.sdfrecon_marks.split(",") if m]
            for seed in seeds:
                print(f"  sdfrecon default, seed {seed}", file=sys.stderr, flush=True)
                # seed 0 keeps its folder's name: the picture reads its strips from work/sdfrecon
                rows = run_sdfrecon(sorted(set(extra) | set(marks)),
                                    args.work / ("sdfrecon" if seed == 0 else f"sdfrecon_seed{seed}"), seed)
                data["sdfrecon_runs"][str(seed)] = {"rows": rows, "measured": data["meta"]["time"]}
            if "0" in data["sdfrecon_runs"]:
                data["sdfrecon"] = data["sdfrecon_runs"]["0"]["rows"]
        for p in peers:
            prog = run_peer(py, p, scene, marks, args.work, args.timeout)
            prog["measured"] = data["meta"]["time"]  # this invocation (peers kept from --out keep theirs)
            prog["rows"] = score_peer(prog, args.work / p, gt)
            data["peers"][p] = prog
            for r in prog["rows"]:
                print(f"  {p} {r['mark']:5g}s  steps {r['steps']:5d}  PSNR {r['psnr']:.2f}  SSIM {r['ssim']:.4f}",
                      file=sys.stderr, flush=True)
            if prog["status"] != "completed":
                print(f"  {p}: {prog['status']}: {prog.get('error')}", file=sys.stderr, flush=True)
    else:
        for p, prog in data["peers"].items():
            prog["rows"] = score_peer(prog, args.work / p, gt)
    data["summary"] = summarize(data["sdfrecon"], data["peers"])
    data["seed_stats"] = seed_stats(data["sdfrecon_runs"], marks) if data["sdfrecon_runs"] else None
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, data)
    png = args.out.with_suffix(".png")
    plot(data, png)
    try:
        data["picture"] = picture(data, ds, args.work, args.out.with_name(args.out.stem + "_views.png"))
    except (OSError, ValueError, IndexError) as e:
        print(f"  no picture of the views: {e}", file=sys.stderr)
        data["picture"] = None
    atomic_write_json(args.out, data)
    if args.md is not None:
        write_md(data, args.md)
    for k, s in data["summary"].items():
        for r in s["rows"]:
            print(f"{k:14s} {r['mark']:5g}s  peer {r['peer_psnr']:6.2f}  sdfrecon {fmt(r['sdfrecon_psnr'], '6.2f')}"
                  f"  gap {fmt(r['gap_db'], '+.2f')}  ratio {fmt(r['speedup'], '.1f')}")
        if s["status"] != "completed":
            print(f"{k:14s} {s['status']}: {s.get('error')}")
    st = data["seed_stats"]
    if st:
        for r in st["marks"]:
            print(f"sdfrecon over seeds {','.join(st['seeds'])} {r['mark']:5g}s  mean {r['mean_psnr']:6.2f}"
                  f"  min {r['min_psnr']:6.2f}  max {r['max_psnr']:6.2f}")
        print(f"sdfrecon ≥ {st['target_db']:g} dB at {marks[-1]:g} s: {st['reached']} of {len(st['seeds'])} runs")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
