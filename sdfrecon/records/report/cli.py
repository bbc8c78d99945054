"""``python -m sdfrecon.records.report <sweep dir> [...]``: (re)write sweep reports from the command
line (:func:`~sdfrecon.records.report.write.write_report` for each directory) and print each table."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import sdfrecon.records.report
from sdfrecon.records.report.write import write_report


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sdfrecon.records.report <sweep dir> [...]``: write each sweep's report; print the table."""
    ap = argparse.ArgumentParser(prog="python -m sdfrecon.records.report",
                                 description=sdfrecon.records.report.__doc__.split("\n\n")[0])
    ap.add_argument("sweep_dirs", nargs="+", type=Path, help="sweep directories (runs/sweeps/<name>/<time>)")
    args = ap.parse_args(argv)
    rc = 0
    for d in args.sweep_dirs:
        try:
            paths = write_report(d)
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            rc = 2
            continue
        data = json.loads(paths["json"].read_text(encoding="utf-8"))
        print(paths["markdown"].read_text(encoding="utf-8").split("\n## ")[0].strip())
        print(f"\nwritten: {', '.join(str(p) for p in paths.values())}")
        if data["counts"].get("completed", 0) != sum(data["counts"].values()):
            rc = max(rc, 1)
    return rc


if __name__ == "__main__":
    sys.exit(main())
