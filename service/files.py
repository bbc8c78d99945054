"""Safe file serving: path confinement, an allow-list of types, ETag / 304 and byte ranges.

Only regular files inside the run directory (after resolving every symbolic link) whose suffix is
on the allow-list are served; anything else is reported as not found, so that a probe learns
nothing about the file system.
"""
from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path
from typing import Iterator

from starlette.requests import Request
from starlette.responses import Response, StreamingResponse

MEDIA_TYPES: dict[str, str] = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".gif": "image/gif",
    ".webp": "image/webp",
    ".mp4": "video/mp4",  # task=export's view videos (H.264): browsers play them, ranges served
    ".ply": "application/ply",
    ".glb": "model/gltf-binary",
    ".stl": "model/stl",
    ".obj": "model/obj",
    ".mtl": "model/mtl",  # a textured OBJ's material (task=export): text naming its texture
    ".npy": "application/octet-stream",  # a mesh's per-vertex error (sdfrecon/evaluation/mesh_error.py)
    ".json": "application/json",
    ".jsonl": "application/x-ndjson",
    ".csv": "text/csv; charset=utf-8",
    ".txt": "text/plain; charset=utf-8",
    ".log": "text/plain; charset=utf-8",
}
"""The allow-list: suffix → media type. No HTML, SVG or scripts (they could run in the page)."""

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".gif", ".webp"})
MESH_SUFFIXES = frozenset({".ply", ".glb", ".stl", ".obj"})
SMALL_FILE = 1 << 20  # files up to this size are read in one go; larger ones are streamed
CHUNK = 1 << 16


def media_type_for(path: str | os.PathLike) -> str | None:
    """Return the media type served for ``path``'s suffix, or None if the type is not allowed."""
    return MEDIA_TYPES.get(Path(path).suffix.lower())


def _bad_component(part: str) -> bool:
    return part in ("", ".", "..") or part.startswith(".") or "\\" in part or "\x00" in part


def safe_path(base: str | os.PathLike, rel: str, *, root: str | os.PathLike | None = None) -> Path | None:
    """Return the real path of ``rel`` inside ``base`` if it may be served, else None.

    Refused: absolute paths, empty, ``.``/``..`` or hidden components, backslashes and NULs, a
    path that (following symbolic links) leaves ``base`` or ``root``, anything that is not a
    regular file, and suffixes not on the allow-list.
    """
    if not rel or rel.startswith("/") or os.path.isabs(rel):
        return None
    parts = rel.split("/")
    if any(_bad_component(p) for p in parts):
        return None
    if media_type_for(rel) is None:
        return None
    base_real = os.path.realpath(base)
    target = os.path.realpath(os.path.join(base_real, *parts))
    for limit in (base_real, os.path.realpath(root) if root is not None else None):
        if limit is not None and os.path.commonpath([limit, target]) != limit:
            return None
    if not os.path.isfile(target) or media_type_for(target) is None:
        return None
    return Path(target)


def etag_for(st: os.stat_result, salt: str = "") -> str:
    """Return a strong ETag (quoted) for a file version: its inode, size, mtime and ``salt``."""
    key = f"{st.st_ino}-{st.st_size}-{st.st_mtime_ns}-{salt}".encode()
    return '"' + hashlib.sha1(key).hexdigest()[:20] + '"'


def _etag_matches(header: str, etag: str) -> bool:
    """Weak comparison of an If-None-Match header against ``etag`` (RFC 9110 §13.1.2)."""
    if header.strip() == "*":
        return True
    bare = etag.removeprefix("W/")
    return any(tag.strip().removeprefix("W/") == bare for tag in header.split(","))


_RANGE = re.compile(r"^\s*bytes\s*=\s*(\d*)\s*-\s*(\d*)\s*$", re.IGNORECASE)


def parse_range(header: str, size: int) -> tuple[int, int] | None | str:
    """Parse a single-range ``Range`` header.

    Returns ``(start, end)`` inclusive for a satisfiable range, ``"unsatisfiable"`` for a range
    outside the file, and None when the header is malformed or asks for several ranges (the
    whole file is then sent, as RFC 9110 allows).
    """
    m = _RANGE.match(header)
    if not m:
        return None
    a, b = m.group(1), m.group(2)
    if not a and not b:
        return None
    if not a:  # suffix range: the last b bytes
        n = int(b)
        if n == 0:
            return "unsatisfiable"
        return (max(0, size - n), size - 1) if size > 0 else "unsatisfiable"
    start = int(a)
    end = int(b) if b else size - 1
    if b and end < start:
        return None
    if start >= size:
        return "unsatisfiable"
    return start, min(end, size - 1)


def _iter_file(path: Path, start: int, length: int) -> Iterator[bytes]:
    with open(path, "rb") as f:
        f.seek(start)
        left = length
        while left > 0:
            chunk = f.read(min(CHUNK, left))
            if not chunk:
                break
            left -= len(chunk)
            yield chunk


def file_response(request: Request, path: Path, media_type: str, *, etag: str | None = None,
                  filename: str | None = None) -> Response:
    """Return a response for ``path``: 200 (whole), 206 (a range), 304 or 416.

    The ETag is derived from the file's stat unless ``etag`` is given (a converted file keeps the
    ETag of its source). ``If-None-Match`` → 304; ``Range`` (one range, honouring ``If-Range``) →
    206, or 416 when outside the file. Raises FileNotFoundError if the file vanished.
    """
    st = os.stat(path)
    size = st.st_size
    tag = etag or etag_for(st)
    headers = {
        "ETag": tag,
        "Accept-Ranges": "bytes",
        "Cache-Control": "no-cache",
        "X-Content-Type-Options": "nosniff",
    }
    if filename:
        headers["Content-Disposition"] = f'inline; filename="{filename}"'
    inm = request.headers.get("if-none-match")
    if inm is not None and _etag_matches(inm, tag):
        return Response(status_code=304, headers=headers)
    start, length, status = 0, size, 200
    rng = request.headers.get("range")
    if_range = request.headers.get("if-range")
    if rng is not None and (if_range is None or if_range.strip() == tag):
        parsed = parse_range(rng, size)
        if parsed == "unsatisfiable":
            return Response(status_code=416, headers={**headers, "Content-Range": f"bytes */{size}"})
        if isinstance(parsed, tuple):
            start, end = parsed
            length, status = end - start + 1, 206
            headers["Content-Range"] = f"bytes {start}-{end}/{size}"
    headers["Content-Length"] = str(length)
    if request.method == "HEAD":
        return Response(status_code=status, headers=headers, media_type=media_type)
    if length <= SMALL_FILE:
        with open(path, "rb") as f:
            f.seek(start)
            body = f.read(length)
        return Response(body, status_code=status, headers=headers, media_type=media_type)
    return StreamingResponse(_iter_file(path, start, length), status_code=status, headers=headers,
                             media_type=media_type)
