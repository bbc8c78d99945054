"""``python -m service --runs runs/ --host 127.0.0.1 --port 8000``: serve a runs directory."""
from __future__ import annotations

import argparse
import ipaddress
import sys
from pathlib import Path

from service.deps import Settings, default_cache_dir
from service.index import DEFAULT_STALE_AFTER_S


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Return the parsed command line."""
    p = argparse.ArgumentParser(prog="python -m service",
                                description="sdfrecon results service: browse runs over HTTP.")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="runs directory (default: runs)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default: 127.0.0.1, loopback only; 0.0.0.0 exposes it)")
    p.add_argument("--port", type=int, default=8000, help="port (default: 8000)")
    p.add_argument("--stale-after", type=float, default=DEFAULT_STALE_AFTER_S, metavar="SECONDS",
                   help="a running run whose heartbeat is older is shown as interrupted (default: 600)")
    p.add_argument("--refresh-interval", type=float, default=1.0, metavar="SECONDS",
                   help="rescan the runs directory at most this often (default: 1; 0: every request)")
    p.add_argument("--cache-dir", type=Path, default=None,
                   help=f"where converted GLB meshes are cached (default: {default_cache_dir()})")
    p.add_argument("--index", type=Path, default=None, metavar="FILE",
                   help="the run index (SQLite; default: RUNS/.sdfrecon-index.sqlite, or under the cache "
                        "directory if RUNS is read-only; on a network file system give a local path)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.add_argument("--no-access-log", action="store_true", help="do not log every request")
    return p.parse_args(argv)


def is_loopback(host: str) -> bool:
    """Return whether ``host`` is a loopback address (or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def main(argv: list[str] | None = None) -> int:
    """Start uvicorn on the runs directory; return the exit status."""
    args = parse_args(argv)
    import uvicorn

    from service.app import create_app

    if not args.runs.is_dir():
        print(f"error: --runs {args.runs}: not a directory", file=sys.stderr)
        return 2
    if not is_loopback(args.host):
        print(f"warning: binding to {args.host}: the service is reachable from other machines",
              file=sys.stderr)
    settings = Settings(runs_dir=args.runs, stale_after_s=args.stale_after,
                        refresh_interval_s=args.refresh_interval,
                        cache_dir=args.cache_dir or default_cache_dir(), index_path=args.index)
    app = create_app(settings)
    print(f"serving {args.runs.resolve()} on http://{args.host}:{args.port}/", flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level,
                access_log=not args.no_access_log)
    return 0


if __name__ == "__main__":
    sys.exit(main())
