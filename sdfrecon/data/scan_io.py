"""Point scans as users have them: read points, normals and sensor origins; write them back.

:func:`read_scan` reads ``.npy``, ``.npz``, ``.ply`` (ascii or binary), ``.xyz``/``.txt``, ``.pts``
(Leica), ``.las``/``.laz`` and ``.e57`` into a :class:`ScanPoints` in the file's own coordinates and
units (no normalisation). :func:`write_scan` writes ``.ply`` (binary little-endian) or
``.xyz``/``.txt``, atomically. Every problem raises :class:`~sdfrecon.config.errors.ConfigError`
whose message starts with the file's path; its field is ``dataset.path`` (the file or its data),
``dataset.key`` (an .npz array), ``dataset.columns`` (text columns) or ``dataset.sensor``.

Names of per-point values, shared by PLY/LAS properties and text columns (:data:`COLUMN_NAMES`):
``x y z``; normals ``nx ny nz`` (also read as ``normal_x`` …); sensor positions ``sensor_x
sensor_y sensor_z``; view directions ``view_x view_y view_z`` (unit vectors from the point toward
the sensor, no distance). An *origin* is where a point was seen from: the segment origin→point
crossed free space. Origins come from, first found wins: the file's sensor positions (columns,
``.npz`` ``origins`` or ``sensor``, an E57 scan's pose), its view directions (the origin is placed
:data:`VIEW_REACH` bounding-box diagonals away, so the free segment leaves the data's box), then
the ``sensor`` argument (one static position for all points).
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.kinds import MIN_POINTS
from sdfrecon.records.atomic import atomic_file

SCAN_SUFFIXES = (".npy", ".npz", ".ply", ".xyz", ".txt", ".pts", ".las", ".laz", ".e57")
TEXT_SUFFIXES = (".xyz", ".txt", ".pts")
WRITE_SUFFIXES = (".ply", ".xyz", ".txt")
#: origins from view directions lie this many bounding-box diagonals from their point
VIEW_REACH = 4.0

_GROUPS = {"points": ("x", "y", "z"), "normals": ("nx", "ny", "nz"),
           "origins": ("sensor_x", "sensor_y", "sensor_z"), "view": ("view_x", "view_y", "view_z")}
COLUMN_NAMES = tuple(n for g in _GROUPS.values() for n in g) + ("_",)
_ALIASES = {"normal_x": "nx", "normal_y": "ny", "normal_z": "nz",  # PCL, CloudCompare
            "normalx": "nx", "normaly": "ny", "normalz": "nz"}
_BY_COUNT = {3: "x y z", 6: "x y z nx ny nz", 9: "x y z nx ny nz sensor_x sensor_y sensor_z"}
_NPZ_KEYS = ("points", "verts", "vertices", "xyz")
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_PLY_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
_HEADER_COLUMNS = "columns:"  # write_scan's text header: "# columns: x y z ..."

Fields = dict[str, np.ndarray]  # "points" (N, 3|6); optional "normals", "origins", "view" (N, 3), "sensor" (3,)


@dataclass
class ScanPoints:
    """A scan in the file's coordinates and units. ``points`` (N, 3) float64; ``normals`` (N, 3)
    float64 of unit length or None; ``origins`` (N, 3) float64 or None: the sensor position each
    point was seen from (free space lies on the segment origin→point)."""

    points: np.ndarray
    normals: np.ndarray | None = None
    origins: np.ndarray | None = None


def read_scan(path: str | os.PathLike[str], key: str | None = None, columns: str | Sequence[str] | None = None,
              sensor: Sequence[float] | None = None) -> ScanPoints:
    """Read a point scan; see the module docstring for formats and names.

    ``key``: the .npz array of points (default the first of points/verts/vertices/xyz; ignored for
    other files). ``columns``: names of a text file's columns, space- or comma-separated, ``_``
    skipping one (e.g. ``"x y z _ _ _ nx ny nz"``); without it 3, 6 or 9 columns are read as x y z
    [+ nx ny nz [+ sensor_x sensor_y sensor_z]], .pts files take their first 3. ``sensor``: one
    static sensor position [x, y, z] for every point, used only where the file gives no origins
    (the file's own wins). Normals are normalised to unit length.
    """
    p = Path(path)
    suf = p.suffix.lower()
    if suf not in SCAN_SUFFIXES:
        raise ConfigError("dataset.path", f"{p}: unsupported point file type {suf!r}; expected one of {SCAN_SUFFIXES}")
    if not p.is_file():
        raise ConfigError("dataset.path", f"{p}: {'a directory, not a point file' if p.is_dir() else 'file not found'}")
    if columns is not None and suf not in TEXT_SUFFIXES:
        raise ConfigError("dataset.columns", f"{p}: columns name the columns of a text file {TEXT_SUFFIXES}, "
                          f"not of a {suf} file")
    static = _check_sensor(sensor, p)
    try:
        where, fields = _READERS[suf](p, key, columns)
    except ConfigError:
        raise
    except Exception as e:  # any library's failure on a bad file: name the file and the cause
        raise ConfigError("dataset.path", f"{p}: cannot read points ({type(e).__name__}: {e})") from e
    return _assemble(where, fields, static)


def write_scan(path: str | os.PathLike[str], points: np.ndarray, normals: np.ndarray | None = None,
               origins: np.ndarray | None = None) -> None:
    """Write points (N, 3), optional normals (N, 3) and sensor origins (N, 3) atomically (a reader
    sees the old file or the new one): ``.ply`` binary little-endian with float32 properties ``x y
    z [nx ny nz] [sensor_x sensor_y sensor_z]`` (float32 keeps ~7 digits: for georeferenced
    coordinates write .xyz), or ``.xyz``/``.txt`` with full float64 precision and a ``# columns:``
    line that :func:`read_scan` follows. Raises ValueError on other suffixes or bad shapes."""
    p = Path(path)
    suf = p.suffix.lower()
    if suf not in WRITE_SUFFIXES:
        raise ValueError(f"{p}: write_scan writes {WRITE_SUFFIXES}, not {suf!r}")
    pts = _rows(points, "points", None)
    parts = [("points", pts)] + [(g, _rows(v, g, len(pts))) for g, v in (("normals", normals), ("origins", origins))
                                 if v is not None]
    names = [n for g, _ in parts for n in _GROUPS[g]]
    data = np.hstack([v for _, v in parts])
    if suf == ".ply":
        header = ["ply", "format binary_little_endian 1.0", "comment written by sdfrecon",
                  f"element vertex {len(data)}", *(f"property float {n}" for n in names), "end_header", ""]
        with atomic_file(p, "wb") as f:
            f.write("\n".join(header).encode("ascii"))
            f.write(data.astype("<f4").tobytes())
    else:
        with atomic_file(p, "w") as f:
            np.savetxt(f, data, fmt="%.17g", header=f"{_HEADER_COLUMNS} {' '.join(names)}", comments="# ")


def _rows(a: Any, what: str, n: int | None) -> np.ndarray:
    """``a`` as an (n, 3) float64 array, else ValueError (write_scan's inputs come from code)."""
    v = np.asarray(a, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or (n is not None and len(v) != n):
        raise ValueError(f"{what} must have shape ({'N' if n is None else n}, 3), got {v.shape}")
    return v


# -- validation ---------------------------------------------------------------------------------

def _check_sensor(sensor: Any, p: Path) -> np.ndarray | None:
    if sensor is None:
        return None
    try:
        s = np.asarray(sensor, dtype=np.float64)
    except (TypeError, ValueError):
        s = None
    if s is None or s.shape != (3,) or not np.isfinite(s).all():
        raise ConfigError("dataset.sensor", f"{p}: sensor must be three finite numbers [x, y, z], got {sensor!r}")
    return s


def _check_points(arr: Any, where: str) -> np.ndarray:
    """Validate an (N, 3) or (N, 6) array of finite numbers; return float64. Messages as
    :func:`sdfrecon.data.points.read_points` has always given them."""
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":
        raise ConfigError("dataset.path", f"{where}: expected numeric points, got dtype {a.dtype}")
    if a.size == 0:
        raise ConfigError("dataset.path", f"{where}: the point set is empty (an array of shape {a.shape})")
    if a.ndim != 2 or a.shape[1] not in (3, 6):
        raise ConfigError("dataset.path", f"{where}: expected an array of shape (N, 3) or (N, 6), got {a.shape}")
    if a.shape[0] < MIN_POINTS:
        raise ConfigError("dataset.path", f"{where}: only {a.shape[0]} points; at least {MIN_POINTS} are needed")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a).all(1)
    if bad.any():
        raise ConfigError("dataset.path", f"{where}: {int(bad.sum())} point(s) contain NaN or Inf "
                          f"(first at row {int(np.argmax(bad))})")
    if float(np.ptp(a[:, :3], axis=0).max()) <= 0:
        raise ConfigError("dataset.path", f"{where}: all points coincide")
    return a


def _check_rows(v: Any, pts: np.ndarray, where: str, what: str, unit: bool) -> np.ndarray:
    """Per-point vectors ``v`` (N, 3) beside points ``pts`` (N, 3): numeric, finite, and, with
    ``unit``, scaled to unit length (a zero vector says no direction: an error, not a guess)."""
    a = np.asarray(v)
    if a.dtype.kind not in "fiu":
        raise ConfigError("dataset.path", f"{where}: expected numeric {what}, got dtype {a.dtype}")
    if a.shape != pts.shape:
        raise ConfigError("dataset.path", f"{where}: {what} have shape {a.shape}, points {pts.shape}")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a).all(1)
    if bad.any():
        raise ConfigError("dataset.path", f"{where}: {int(bad.sum())} row(s) of {what} contain NaN or Inf "
                          f"(first at row {int(np.argmax(bad))})")
    if not unit:
        return a
    length = np.linalg.norm(a, axis=1, keepdims=True)
    zero = length[:, 0] <= 1e-12
    if zero.any():
        raise ConfigError("dataset.path", f"{where}: {int(zero.sum())} of the {what} have zero length "
                          f"(first at row {int(np.argmax(zero))})")
    return a / length


def _assemble(where: str, fields: Fields, static: np.ndarray | None) -> ScanPoints:
    a = _check_points(fields["points"], where)
    normals = fields.get("normals")
    if a.shape[1] == 6:  # an (N, 6) .npy: points and normals side by side
        a, normals = a[:, :3], a[:, 3:]
    n = None if normals is None else _check_rows(normals, a, where, "normals", unit=True)
    if fields.get("origins") is not None:
        o = _check_rows(fields["origins"], a, where, "sensor origins", unit=False)
    elif fields.get("view") is not None:
        # no distance is known: go far enough that the free segment crosses all of the data's box
        reach = VIEW_REACH * float(np.linalg.norm(np.ptp(a, axis=0)))
        o = a + _check_rows(fields["view"], a, where, "view directions", unit=True) * reach
    else:
        if fields.get("sensor") is not None:  # the file's one sensor position wins over the argument
            s = np.asarray(fields["sensor"])
            if s.dtype.kind not in "fiu" or s.shape != (3,) or not np.isfinite(s).all():
                raise ConfigError("dataset.path", f"{where}: the file's sensor must be 3 finite numbers, "
                                  f"got an array of shape {s.shape}, dtype {s.dtype}")
            static = s.astype(np.float64)
        o = None if static is None else np.tile(static, (len(a), 1))
    return ScanPoints(a, n, o)


def _named(values: Mapping[str, np.ndarray], where: str, field: str) -> Fields:
    """Group per-point columns by name (:data:`_GROUPS`) into (N, 3) arrays; a group must be given
    whole or not at all, and x y z must be there."""
    values = {_ALIASES.get(k.lower(), k.lower()): v for k, v in values.items()}
    out: Fields = {}
    for group, names in _GROUPS.items():
        have = [n for n in names if n in values]
        if len(have) == 3:
            out[group] = np.column_stack([values[n] for n in names])
        elif have or group == "points":
            raise ConfigError(field, f"{where}: has {' '.join(have) or 'none'} of {' '.join(names)}; "
                              f"{'all three are needed' if group == 'points' else 'give all three or none'} "
                              f"(found {' '.join(values)})")
    return out


# -- formats ------------------------------------------------------------------------------------

def _read_npy(p: Path, key: str | None, columns: Any) -> tuple[str, Fields]:
    return f"{p}", {"points": np.load(p, allow_pickle=False)}


def _read_npz(p: Path, key: str | None, columns: Any) -> tuple[str, Fields]:
    with np.load(p, allow_pickle=False) as z:
        keys = list(z.keys())
        k = key or next((c for c in _NPZ_KEYS if c in keys), None)
        if k is None or k not in keys:
            raise ConfigError("dataset.key", f"{p}: no array {key or 'points/verts'!r}; the file holds {keys}")
        fields: Fields = {"points": z[k]}
        if "normals" in keys:
            fields["normals"] = z["normals"]
        if "origins" in keys:
            fields["origins"] = z["origins"]
        elif "sensor" in keys:  # one position (3,) for the whole scan
            fields["sensor"] = z["sensor"]
    return f"{p}[{k!r}]", fields


def _read_ply(p: Path, key: str | None, columns: Any) -> tuple[str, Fields]:
    size = p.stat().st_size
    with open(p, "rb") as f:
        if f.readline(64).strip() != b"ply":
            raise ValueError("not a PLY file (its first line is not 'ply')")
        fmt, elements = None, []  # elements: [name, count, [(property, numpy type or None for a list)]]
        while True:
            line = f.readline(4096)
            if not line:
                raise ValueError("the PLY header has no end_header line")
            tok = line.decode("ascii", "replace").split()
            if not tok or tok[0] in ("comment", "obj_info"):
                continue
            if tok[0] == "end_header":
                break
            if tok[0] == "format" and len(tok) >= 2 and tok[1] in _PLY_FORMATS:
                fmt = tok[1]
            elif tok[0] == "element" and len(tok) == 3 and tok[2].isdigit():
                elements.append((tok[1], int(tok[2]), []))
            elif tok[0] == "property" and elements and len(tok) == 5 and tok[1] == "list":
                elements[-1][2].append((tok[4], None))
            elif tok[0] == "property" and elements and len(tok) == 3 and tok[1] in _PLY_TYPES:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
            else:
                raise ValueError(f"unexpected PLY header line {line.decode('ascii', 'replace').strip()!r}")
        names = [e[0] for e in elements]
        if fmt is None or "vertex" not in names:
            raise ValueError(f"the PLY header has {'no format line' if fmt is None else 'no vertex element'}")
        vi = names.index("vertex")
        _, count, props = elements[vi]
        if any(t is None for _, t in props):
            raise ValueError("the vertex element has a list property")
        before = elements[:vi]
        if fmt == "ascii":
            lines = [ln for ln in f.read().decode("ascii").splitlines() if ln.strip()]
            skip = sum(e[1] for e in before)
            rows = lines[skip:skip + count]
            if len(rows) < count:
                raise ValueError(f"the PLY file is truncated: {len(rows)} of {count} vertex lines")
            table = np.loadtxt(rows, ndmin=2) if count else np.zeros((0, len(props)))
            if table.shape[1] != len(props):
                raise ValueError(f"vertex lines have {table.shape[1]} values, the header names {len(props)}")
            values = {n: table[:, i] for i, (n, _) in enumerate(props)}
        else:
            if any(t is None for e in before for _, t in e[2]):
                raise ConfigError("dataset.path", f"{p}: this binary PLY file has element "
                                  f"{next(e[0] for e in before if any(t is None for _, t in e[2]))!r} with "
                                  "list properties before its vertex element; the reader cannot skip it — "
                                  "write the vertex element first (most tools do)")
            end = _PLY_FORMATS[fmt]
            for _, n, pr in before:  # fixed-size rows: skip them whole
                f.seek(n * np.dtype([(q, end + t) for q, t in pr]).itemsize, os.SEEK_CUR)
            dt = np.dtype([(n, end + t) for n, t in props])
            need = count * dt.itemsize
            if f.tell() + need > size:  # before reading: a corrupt count must not allocate gigabytes
                raise ValueError(f"the PLY file is truncated: {count} vertices need {need} bytes, "
                                 f"{max(size - f.tell(), 0)} are left")
            table = np.frombuffer(f.read(need), dtype=dt, count=count)
            values = {n: table[n].astype(np.float64) for n, _ in props}
    return f"{p}", _named(values, f"{p}", "dataset.path")


def _read_text(p: Path, key: str | None, columns: str | Sequence[str] | None) -> tuple[str, Fields]:
    lines = p.read_text(encoding="utf-8").replace(",", " ").splitlines()
    spec, src = columns, ""
    for i, ln in enumerate(lines):  # leading comments (a '# columns:' line), then a .pts count line
        s = ln.strip()
        if s.startswith("#"):
            if spec is None and s.lstrip("# ").startswith(_HEADER_COLUMNS):
                spec, src = s.lstrip("# ")[len(_HEADER_COLUMNS):], f" (from the file's line {i + 1})"
            continue
        if s and p.suffix.lower() == ".pts" and len(s.split()) == 1 and s.lstrip("+").isdigit():
            lines[i] = ""  # Leica's point count; the rows themselves say how many there are
        if s:
            break
    with warnings.catch_warnings():  # an empty file: our error says so, not numpy's warning
        warnings.simplefilter("ignore", UserWarning)
        table = np.loadtxt(lines, comments="#", ndmin=2)
    k = table.shape[1]
    if table.size == 0:
        return f"{p}", {"points": table}
    if spec is None:
        pts_file = p.suffix.lower() == ".pts" and k >= 3  # x y z [intensity] [r g b]
        spec = " ".join(["x", "y", "z"] + ["_"] * (k - 3)) if pts_file else _BY_COUNT.get(k)
    if spec is None:
        raise ConfigError("dataset.columns", f"{p}: {k} column{'s' if k != 1 else ''} per row; only 3 (x y z), "
                          "6 (+ nx ny nz) or 9 (+ sensor_x sensor_y sensor_z) are read unnamed — give "
                          "dataset.columns, e.g. 'x y z _ nx ny nz' ('_' skips a column)")
    names = spec.replace(",", " ").split() if isinstance(spec, str) else [str(n).strip() for n in spec]
    where = f"{p}: columns {' '.join(names)!r}{src}"
    unknown = [n for n in names if n not in COLUMN_NAMES]
    twice = sorted({n for n in names if n != "_" and names.count(n) > 1})
    if unknown or twice or len(names) != k:
        why = (f"unknown name(s) {unknown}; known are {' '.join(COLUMN_NAMES)}" if unknown else
               f"{twice} named twice" if twice else f"names {len(names)} columns, the file has {k} per row")
        raise ConfigError("dataset.columns", f"{where}: {why}")
    return f"{p}", _named({n: table[:, i] for i, n in enumerate(names) if n != "_"}, where, "dataset.columns")


def _read_las(p: Path, key: str | None, columns: Any) -> tuple[str, Fields]:
    import laspy  # .laz through the lazrs backend

    las = laspy.read(str(p))
    xyz = np.asarray(las.xyz, dtype=np.float64)  # scaled and offset: file units
    values = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}
    known = set(COLUMN_NAMES) - {"x", "y", "z", "_"}
    for name in las.point_format.extra_dimension_names:
        if _ALIASES.get(name.lower(), name.lower()) in known:
            values[name] = np.asarray(las[name], dtype=np.float64)
    return f"{p}", _named(values, f"{p}", "dataset.path")


def _read_e57(p: Path, key: str | None, columns: Any) -> tuple[str, Fields]:
    import pye57

    pts: list[np.ndarray] = []
    origins: list[np.ndarray] = []
    e57 = pye57.E57(str(p))
    try:
        for i in range(e57.scan_count):
            data = e57.read_scan(i, ignore_missing_fields=True, intensity=False, colors=False,
                                 row_column=False, transform=True)  # world frame (the scan's pose applied)
            xyz = np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]]).astype(np.float64)
            if "cartesianInvalidState" in data:  # pye57 drops invalid points itself; guard anyway
                xyz = xyz[np.asarray(data["cartesianInvalidState"]) == 0]
            pts.append(xyz)
            # the pose's translation is the scanner's position, the origin of the scan's local frame
            # (no pose: local = world, the scanner at the world origin; pye57 then gives zeros)
            origins.append(np.tile(np.asarray(e57.get_header(i).translation, dtype=np.float64), (len(xyz), 1)))
    finally:
        e57.close()
    if not pts:
        return f"{p}", {"points": np.zeros((0, 3))}
    return f"{p}", {"points": np.vstack(pts), "origins": np.vstack(origins)}


_READERS: dict[str, Callable[[Path, Any, Any], tuple[str, Fields]]] = {
    ".npy": _read_npy, ".npz": _read_npz, ".ply": _read_ply, ".xyz": _read_text, ".txt": _read_text,
    ".pts": _read_text, ".las": _read_las, ".laz": _read_las, ".e57": _read_e57}
