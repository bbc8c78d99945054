"""Where the runs under a directory stand — a sweep on a cluster, or all of ``runs/`` — read from
their records alone (no torch, no service), so it works from the driver, a login node or a cron job:

    python -m sdfrecon.records.status runs/sweeps/beta/20261215-101500-000000      (make status DIR=…)
    python -m sdfrecon.records.status runs --json

One line per run: its directory, status (a ``running`` record whose heartbeat is older than
``--stale-after`` seconds shows as ``stale`` — its process is gone or its node lost), the host it
ran on, steps, training seconds, PSNR, Chamfer-L1 (% of the diagonal) and, for a failed run, the
first line of its error (a job lost with its node: "Ray lost the job: NodeDiedError ..."); a
column ``tries`` where Ray retried a job after a lost node; then the counts by status and by host.
Exit status 0 when every run completed, 1 when any failed, is stale or has an unreadable record, 3
while some still run.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Sequence

from sdfrecon.records.runs import read_run
from sdfrecon.records.scan import scan_run_dirs

DEFAULT_STALE_AFTER_S = 600.0


def _ts(value: Any) -> float | None:
    try:
        return datetime.fromisoformat(str(value)).timestamp()
    except (TypeError, ValueError):
        return None


def run_status(rec: dict[str, Any] | None, status: str, now: float, stale_after_s: float) -> str:
    """The status to show: the record's, ``stale`` for a running one without a recent heartbeat."""
    if rec is None:
        return "error"
    if status == "running":
        beat = _ts(rec.get("heartbeat_at"))
        if beat is None or now - beat > stale_after_s:
            return "stale"
    return status


def collect(root: str | Path, stale_after_s: float = DEFAULT_STALE_AFTER_S, now: float | None = None
            ) -> list[dict[str, Any]]:
    """One dict per run directory under ``root``: ``run``, ``status``, ``host``, ``steps``,
    ``train_seconds``, ``psnr``, ``chamfer_pct``, ``error``."""
    now = time.time() if now is None else now
    root = Path(root)
    rows = []
    for d in scan_run_dirs(root):
        info = read_run(d, root)
        rec = info.record or {}
        s = rec.get("summary") or {}
        err = (rec.get("error") or {}).get("message") or info.problem
        cd = s.get("chamfer_l1_frac")
        rows.append({"run": d.relative_to(root).as_posix(),
                     "status": run_status(info.record, info.status, now, stale_after_s),
                     "host": rec.get("host"),
                     "steps": s.get("steps"), "train_seconds": s.get("train_seconds"), "psnr": s.get("psnr"),
                     "chamfer_pct": None if cd is None else 100.0 * float(cd),
                     "tries": 1 + len(rec.get("attempts") or []),  # > 1: Ray retried it after a lost node
                     "error": str(err).splitlines()[0][:160] if err else None})
    return rows


def _fmt(v: Any, spec: str) -> str:
    return "—" if v is None else format(v, spec)


def render(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as an aligned text table, then counts by status and by host."""
    head: tuple[str, ...] = ("run", "status", "host", "steps", "train s", "PSNR", "CD-L1 %", "error")
    body = [(r["run"], r["status"], r["host"] or "—", _fmt(r["steps"], "d"), _fmt(r["train_seconds"], ".0f"),
             _fmt(r["psnr"], ".2f"), _fmt(r["chamfer_pct"], ".3f"), r["error"] or "") for r in rows]
    if any(r.get("tries", 1) > 1 for r in rows):  # a column only where a job was retried
        head = (*head[:2], "tries", *head[2:])
        body = [(*b[:2], str(r.get("tries", 1)), *b[2:]) for b, r in zip(body, rows)]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in [head, *body]]
    by_status: dict[str, int] = {}
    by_host: dict[str, int] = {}
    for r in rows:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
        by_host[r["host"] or "—"] = by_host.get(r["host"] or "—", 0) + 1
    lines.append(f"{len(rows)} runs: " + ", ".join(f"{n} {k}" for k, n in sorted(by_status.items()))
                 + "; hosts: " + ", ".join(f"{k} {n}" for k, n in sorted(by_host.items())))
    return "\n".join(lines)


def exit_code(rows: Sequence[dict[str, Any]]) -> int:
    """0 all completed, 1 any failed / stale / unreadable / interrupted, 3 some still running."""
    states = {r["status"] for r in rows}
    if states & {"failed", "stale", "error", "interrupted"}:
        return 1
    return 3 if "running" in states else 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sdfrecon.records.status", description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", nargs="?", default="runs", help="a sweep directory or a runs directory (default: runs)")
    ap.add_argument("--stale-after", type=float, default=DEFAULT_STALE_AFTER_S, metavar="SECONDS",
                    help="a running record without a heartbeat for this long shows as stale (default 600)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    args = ap.parse_args(argv)
    root = Path(args.dir)
    if not root.is_dir():
        print(f"error: {root}: no such directory", file=sys.stderr)
        return 2
    rows = collect(root, args.stale_after)
    print(json.dumps(rows, indent=1) if args.json else render(rows))
    return exit_code(rows)


if __name__ == "__main__":
    sys.exit(main())
