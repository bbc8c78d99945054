"""The record layer is torch-free: every module of ``sdfrecon.records`` (found on disk, so a new one
is checked too), and the results service's app on top of it, import no torch, numpy, Hydra or
OmegaConf, and nothing of sdfrecon outside ``sdfrecon.records`` (checked in a fresh process)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "numpy", "hydra", "omegaconf", "pyvista", "vtk", "matplotlib", "PIL")


def record_modules() -> list[str]:
    """Every importable module of ``sdfrecon/records/`` (``__main__`` modules left out: they run)."""
    out = []
    for p in sorted((ROOT / "sdfrecon" / "records").rglob("*.py")):
        parts = p.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__main__":
            continue
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def _loaded_after(imports: list[str]) -> tuple[list[str], list[str]]:
    code = ("import sys\n" + "".join(f"import {m}\n" for m in imports)
            + f"heavy = sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})\n"
            "ours = sorted(m for m in sys.modules if m.split('.')[0] == 'sdfrecon')\n"
            "print(','.join(heavy)); print(','.join(ours))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    heavy, ours = (line.split(",") if line else [] for line in r.stdout.splitlines()[-2:])
    return heavy, ours


def test_the_record_modules_are_found():
    mods = record_modules()
    assert {"sdfrecon.records", "sdfrecon.records.runs", "sdfrecon.records.report.write"} <= set(mods)


def test_the_record_layer_imports_no_torch():
    heavy, ours = _loaded_after(record_modules())
    assert heavy == [], heavy
    assert [m for m in ours if m != "sdfrecon" and not m.startswith("sdfrecon.records")] == []


def test_the_service_imports_no_torch_and_only_the_record_layer():
    heavy, ours = _loaded_after(["service.app", "service.__main__"])
    assert not {"torch", "hydra", "omegaconf", "pyvista", "vtk"} & set(heavy), heavy
    assert ours and all(m == "sdfrecon" or m.startswith("sdfrecon.records") for m in ours), ours
