"""Helpers of the benchmark-script tests."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BUNNY = REPO.parent / "shared" / "data" / "bunny_pointcloud.npz"


def _run(script: str, *args: str) -> None:
    """Run ``benchmarks/<script>`` with ``args``; fail with its stderr's tail if it fails."""
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), *args], cwd=REPO,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
