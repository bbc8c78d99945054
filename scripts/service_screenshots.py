"""Screenshots of the results service's pages at 1400×900 (the README's pictures).

    .venv/bin/python scripts/service_screenshots.py --runs RUNS_DIR --out docs/screenshots \\
        --run RUN_ID --compare RUN_ID --compare RUN_ID --sweep SWEEP_ID

Starts ``python -m service`` over RUNS_DIR on a free port, opens each page in headless Chromium
(the driver of the service's browser tests), waits until its plots and meshes are drawn and writes
``list.png``, ``run.png``, ``compare.png`` and ``sweep.png`` (palette PNGs, small) into --out. The
run page is shown with its mesh coloured by the error to the ground truth when it has one
(``--run-mode``). Fails, naming the page, when a page logs an error or does not finish drawing.
"""
from __future__ import annotations

import argparse
import io
import sys
import tempfile
from pathlib import Path
from urllib.parse import quote, urlencode

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tests.service.svc_browser import Browser, find_chromium  # noqa: E402
from tests.service.svc_helpers import LiveServer  # noqa: E402

W, H = 1400, 900
READY_VIEWERS = ("[...document.querySelectorAll('.viewer[data-src]')].every(v => v.dataset.state === 'ready'"
                 " && v.dataset.errorState !== 'loading' && v.dataset.gtState !== 'loading')")


def save_png(png: bytes, path: Path, colors: int = 256) -> Path:
    """Write ``png`` as an adaptive-palette PNG (a fraction of the size of the RGB one)."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    img.quantize(colors=colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        path, format="PNG", optimize=True)
    return path


def shoot(b: Browser, url: str, ready: str | None, out: Path, before: str | None = None) -> Path:
    """Open ``url``, wait for ``ready`` (a JS expression), run ``before``, write the viewport."""
    b.goto(url)
    if ready:
        b.wait_for(ready, 120)
    if before:
        b.evaluate(before)
        b.wait_for(ready or "true", 60)
    b.evaluate("new Promise(r => { let k = 8; const f = () => --k ? requestAnimationFrame(f) : r(); requestAnimationFrame(f); })")
    errors = b.console_errors()
    if errors:
        raise RuntimeError(f"{url}: {errors}")
    return save_png(b.screenshot(), out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, required=True, help="runs directory to serve")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "screenshots")
    ap.add_argument("--run", required=True, help="run id for run.png")
    ap.add_argument("--run-mode", default="error", choices=["shaded", "normals", "wireframe", "error"])
    ap.add_argument("--compare", action="append", default=[], help="run ids for compare.png (2-4)")
    ap.add_argument("--sweep", help="sweep id for sweep.png")
    ap.add_argument("--list-query", default="", help="query string of the runs list, e.g. task=fit_images")
    args = ap.parse_args(argv)
    chromium = find_chromium()
    if chromium is None:
        print("error: no chromium (apt-get install chromium)", file=sys.stderr)
        return 2
    if not args.runs.is_dir():
        print(f"error: {args.runs}: not a directory", file=sys.stderr)
        return 2
    if args.compare and not 2 <= len(args.compare) <= 4:
        print("error: --compare takes 2 to 4 run ids", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="sdf-shots-") as tmp:
        srv = LiveServer(args.runs, Path(tmp) / "glb")
        try:
            with Browser(chromium) as b:
                b.send("Emulation.setDeviceMetricsOverride", width=W, height=H, deviceScaleFactor=1, mobile=False)
                done = [shoot(b, f"{srv.url}/?{args.list_query}", None, args.out / "list.png")]
                mode = (f"(() => {{ const r = document.querySelector('#viewer-tools input[value={args.run_mode}]');"
                        " if (r && !r.disabled) r.click(); })()")
                done.append(shoot(b, f"{srv.url}/runs/{quote(args.run, safe='')}",
                                  READY_VIEWERS + " && document.getElementById('metrics').dataset.state === 'ready'",
                                  args.out / "run.png", mode))
                if args.compare:
                    url = f"{srv.url}/compare?" + urlencode([("run", r) for r in args.compare])
                    done.append(shoot(b, url, READY_VIEWERS + " && (document.getElementById('compare-time') || {dataset:"
                                      " {state: 'ready'}}).dataset.state === 'ready'", args.out / "compare.png", mode))
                if args.sweep:
                    done.append(shoot(b, f"{srv.url}/sweeps/{quote(args.sweep, safe='')}",
                                      "(document.getElementById('sweep-parallel') || {dataset: {state: 'ready'}})"
                                      ".dataset.state === 'ready'", args.out / "sweep.png"))
        finally:
            srv.stop()
    for p in done:
        print(f"{p}  {p.stat().st_size // 1024} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
