"""Camera poses from a folder of photos by structure-from-motion: COLMAP's SIFT features, matching and
incremental mapping through its Python bindings (``pycolmap``, CPU), cached as a COLMAP model that
:func:`~sdfrecon.data.colmap.load_colmap` reads.

Stages (each with a progress bar): feature extraction (SIFT on the photos scaled to at most
``max_image_size`` pixels, at most ``max_features`` per photo; one camera shared by every photo, its
focal length refined by bundle adjustment), matching (every pair, or each photo with its
``overlap`` neighbours in name order; geometric verification by RANSAC), incremental mapping (the
largest model kept). What is written, under ``<folder>/<sfm_dir>/``::

    database.db     COLMAP's database (keypoints, matches, two-view geometries)
    sparse/0/       the model: cameras.bin, images.bin, points3D.bin (COLMAP's world)
    sfm.json        what was run on what (the cache key), images registered, seconds per stage

The cache key is every photo's name, size and modification time plus the options: the same folder
run again reuses the model, a changed photo or option recomputes it. The stages run in a process of their
own (spawned), so COLMAP's native code, its OpenMP runtime and its memory never share the fit's
process: a crash there is an error here, not a lost run. The whole directory is built in a
temporary sibling and renamed into place only when the mapping registered enough photos, so a
failed, crashed or interrupted run leaves the previous model (or none), never half of one.

Too few photos registered (fewer than ``min_registered`` of them, or fewer than 3) is a
:class:`~sdfrecon.config.errors.ConfigError` on ``dataset.root`` that says how many did and the
likely reason, read from the database: photos with few features (blur, no texture), no pair with
enough verified matches (too little overlap, unrelated photos).
"""
from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.colmap_models import SUPPORTED

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")
CACHE_VERSION = 1
MIN_FEATURES = 200  # a photo with fewer SIFT features is blurred or shows no texture
INIT_INLIERS = 100  # the mapper's default: verified matches its first pair needs


@dataclass(frozen=True)
class SfmOptions:
    """What the structure-from-motion run does (``dataset.sfm.*`` of ``dataset=photos``).

    ``camera_model``: COLMAP's model of the (one, shared) camera: SIMPLE_PINHOLE, PINHOLE,
    SIMPLE_RADIAL (the default: one radial term, as COLMAP guesses for unknown lenses), RADIAL or
    OPENCV. ``single_camera``: one camera for every photo (one phone or camera at one zoom); false:
    one per photo. ``max_image_size``: SIFT runs on photos scaled to at most this many pixels on
    their long side. ``max_features``: SIFT features kept per photo. ``matcher``: ``exhaustive``
    (every pair: up to a few hundred photos) or ``sequential`` (each photo with its ``overlap``
    successors in name order: a video's frames). ``min_registered``: the share of photos that must
    register for the model to be used. ``seed``: the mapper's random seed."""

    camera_model: str = "SIMPLE_RADIAL"
    single_camera: bool = True
    max_image_size: int = 1600
    max_features: int = 8192
    matcher: str = "exhaustive"
    overlap: int = 10
    min_registered: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if self.camera_model not in SUPPORTED:
            raise ConfigError("dataset.sfm.camera_model", f"expected one of {SUPPORTED}, got {self.camera_model!r}")
        for key, lo in (("max_image_size", 64), ("max_features", 64), ("overlap", 1)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"dataset.sfm.{key}", f"expected an integer ≥ {lo}, got {v!r}")
        if self.matcher not in ("exhaustive", "sequential"):
            raise ConfigError("dataset.sfm.matcher", f"expected 'exhaustive' or 'sequential', got {self.matcher!r}")
        if isinstance(self.min_registered, bool) or not isinstance(self.min_registered, (int, float)) \
                or not 0.0 < float(self.min_registered) <= 1.0:
            raise ConfigError("dataset.sfm.min_registered", f"expected a share in (0, 1], got {self.min_registered!r}")
        if not isinstance(self.single_camera, bool):
            raise ConfigError("dataset.sfm.single_camera", f"expected true or false, got {self.single_camera!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError("dataset.sfm.seed", f"expected an integer, got {self.seed!r}")


@dataclass
class SfmResult:
    """A finished (or cached) run: the model's directory, the photos found and registered (names),
    seconds per stage (of the run that made it) and whether it came from the cache."""

    sparse: Path
    photos: list[str]
    registered: list[str]
    seconds: dict[str, float]
    cached: bool


def list_photos(folder: Path) -> list[str]:
    """The photos (``.jpg``/``.jpeg``/``.png``, any case, not hidden) directly in ``folder``, sorted."""
    return sorted(p.name for p in folder.iterdir()
                  if p.is_file() and p.suffix.lower() in PHOTO_SUFFIXES and not p.name.startswith("."))


def _check_sizes(folder: Path, names: Sequence[str]) -> tuple[int, int]:
    """The photos' common size (width, height), read from their headers; a ConfigError naming two
    photos of different sizes or one that cannot be read."""
    from PIL import Image, UnidentifiedImageError

    first: tuple[str, tuple[int, int]] | None = None
    for n in names:
        try:
            with Image.open(folder / n) as im:
                size = im.size
        except (OSError, UnidentifiedImageError) as e:
            raise ConfigError("dataset.root", f"{folder / n}: not a readable image ({e})") from e
        if first is None:
            first = (n, size)
        elif size != first[1]:
            raise ConfigError("dataset.root", f"{folder}: the photos must share one size (one camera): {first[0]} is "
                              f"{first[1][0]}×{first[1][1]}, {n} is {size[0]}×{size[1]}; resize or rotate them to one size")
    assert first is not None
    return first[1]


def cache_key(folder: Path, names: Sequence[str], opts: SfmOptions) -> str:
    """SHA-256 (24 hex digits) of every photo's name, size and mtime and the options."""
    h = hashlib.sha256(json.dumps({"v": CACHE_VERSION, "opts": asdict(opts)}, sort_keys=True).encode())
    for n in names:
        st = (folder / n).stat()
        h.update(f"{n}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:24]


def _diagnose(db: Path, names: Sequence[str]) -> str:
    """Why few photos registered, from COLMAP's database: photos with few features, and the most
    verified matches any pair has."""
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            kp = dict(con.execute("SELECT images.name, keypoints.rows FROM keypoints JOIN images "
                                  "ON keypoints.image_id = images.image_id").fetchall())
            best = con.execute("SELECT MAX(rows) FROM two_view_geometries WHERE config >= 2").fetchone()[0] or 0
        finally:
            con.close()
    except sqlite3.Error as e:
        return f"(the database could not be read: {e})"
    few = [n for n in names if kp.get(n, 0) < MIN_FEATURES]
    why = []
    if few:
        why.append(f"{len(few)} photo(s) have fewer than {MIN_FEATURES} features ({', '.join(few[:3])}"
                   f"{'…' if len(few) > 3 else ''}: blurred, or surfaces without texture)")
    why.append(f"the best-matched pair shares {best} verified matches (the mapper starts from a pair with "
               f"{INIT_INLIERS}; too few means too little overlap between the photos, unrelated photos, or "
               "no texture)")
    return "; ".join(why)


def _count_rows(db: Path, sql: str) -> int | None:
    """A count from COLMAP's database while it is being written (None when it is locked)."""
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.05)
        try:
            return int(con.execute(sql).fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return None


def _with_bar(desc: str, total: int, work: Callable[[], object], poll: Callable[[], int | None] | None,
              progress: bool, unit: str = "photo") -> tuple[object, float]:
    """Run ``work`` in a thread under a progress bar of ``total`` steps that ``poll`` (the steps
    done so far, or None) updates twice a second; returns (its result, seconds)."""
    from sdfrecon.records.progress import progress as bar_of

    out: dict[str, object] = {}

    def target() -> None:
        try:
            out["value"] = work()
        except BaseException as e:  # re-raised in the caller's thread
            out["error"] = e

    t0 = time.perf_counter()
    with bar_of(total=total, desc=desc, unit=unit, disable=not progress) as bar:
        th = threading.Thread(target=target, daemon=True)
        th.start()
        while th.is_alive():
            th.join(0.5)
            n = poll() if poll is not None else None
            if n is not None and n > bar.n:
                bar.update(min(n, total) - bar.n)
        bar.update(total - bar.n)
    if "error" in out:
        raise out["error"]  # type: ignore[misc]
    return out.get("value"), time.perf_counter() - t0


def _stages(folder: Path, names: list[str], opts: SfmOptions, tmp: Path, progress: bool) -> dict:
    """Features, matching and mapping of ``names`` in ``folder`` into ``tmp`` (database.db,
    sparse/0, sfm.json less its key); the run's facts. Raises ConfigError when too few register."""
    import pycolmap

    pycolmap.logging.minloglevel = 3  # COLMAP's own log off: the bars say what runs, the errors here why it failed
    db = tmp / "database.db"
    ext = pycolmap.FeatureExtractionOptions()
    ext.max_image_size = opts.max_image_size
    ext.sift.max_num_features = opts.max_features
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = opts.camera_model
    mode = pycolmap.CameraMode.SINGLE if opts.single_camera else pycolmap.CameraMode.PER_IMAGE
    seconds: dict[str, float] = {}
    _, seconds["features"] = _with_bar(
        "SfM features", len(names),
        lambda: pycolmap.extract_features(db, folder, image_names=names, camera_mode=mode, reader_options=reader,
                                          extraction_options=ext, device=pycolmap.Device.cpu),
        lambda: _count_rows(db, "SELECT COUNT(*) FROM keypoints"), progress)
    n = len(names)
    if opts.matcher == "exhaustive":
        pairs = n * (n - 1) // 2
        match: Callable[[], object] = lambda: pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
    else:
        po = pycolmap.SequentialPairingOptions()
        po.overlap = opts.overlap
        pairs = sum(min(opts.overlap, n - 1 - i) for i in range(n))
        match = lambda: pycolmap.match_sequential(db, pairing_options=po, device=pycolmap.Device.cpu)
    _, seconds["matching"] = _with_bar(
        "SfM matching", pairs, match, lambda: _count_rows(db, "SELECT COUNT(*) FROM two_view_geometries"),
        progress, unit="pair")
    mo = pycolmap.IncrementalPipelineOptions()
    mo.random_seed = opts.seed
    mo.mapper.random_seed = opts.seed
    mo.triangulation.random_seed = opts.seed
    mo.multiple_models = True
    state = {"n": 0}

    def tick() -> None:
        state["n"] += 1

    (tmp / "models").mkdir()
    models, seconds["mapping"] = _with_bar(
        "SfM mapping", n,
        lambda: pycolmap.incremental_mapping(db, folder, tmp / "models", mo, next_image_callback=tick),
        lambda: state["n"], progress)
    models = models or {}
    best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)  # type: ignore[union-attr]
    registered = sorted(best.images[i].name for i in best.reg_image_ids()) if best is not None else []
    need = max(3, int(-(-opts.min_registered * n // 1)))
    if len(registered) < need:
        raise ConfigError("dataset.root", f"{folder}: structure-from-motion registered {len(registered)} of {n} "
                          f"photos (needs {need}): {_diagnose(db, names)}")
    (tmp / "sparse" / "0").mkdir(parents=True)
    best.write_binary(str(tmp / "sparse" / "0"))  # type: ignore[union-attr]
    shutil.rmtree(tmp / "models")
    return {"pycolmap": pycolmap.__version__, "options": asdict(opts), "photos": names, "registered": registered,
            "n_points3D": int(best.num_points3D()),  # type: ignore[union-attr]
            "mean_reprojection_error_px": float(best.compute_mean_reprojection_error()),  # type: ignore[union-attr]
            "seconds": {k: round(v, 2) for k, v in seconds.items()}}


def _child(conn: Any, folder: str, names: list[str], opts: dict, tmp: str, progress: bool) -> None:
    """The SfM process: :func:`_stages`, its result (or error) sent back through ``conn``."""
    try:
        conn.send(("ok", _stages(Path(folder), names, SfmOptions(**opts), Path(tmp), progress)))
    except ConfigError as e:
        conn.send(("config", e.field, str(e)[len(e.field) + 2:]))
    except BaseException as e:  # noqa: BLE001 (anything else: its type and text, for the parent to raise)
        conn.send(("error", f"{type(e).__name__}: {e}"))
    finally:
        conn.close()


#: the SfM process's entry point (a module attribute: tests put a crashing one in its place)
CHILD: Callable[..., None] = _child


def _died(folder: Path, code: int | None, tmp: Path) -> str:
    """The error for an SfM process that died with ``code`` (negative: the signal) before it sent
    anything. A SIGBUS there is COLMAP's SQLite database (memory-mapped in ``tmp``) losing its
    backing store: most often the disk under ``tmp`` filled up, so that says how much is free."""
    import signal

    how = f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"
    hint = "run it again; if it repeats, fewer features: dataset.sfm.max_features=4096"
    if code == -signal.SIGBUS:
        try:
            free = f"{shutil.disk_usage(tmp.parent).free / 2**20:.0f} MB free there now"
        except OSError:
            free = "its free space unknown"
        how = f"signal {-code}, SIGBUS: its database in {tmp.parent} lost its backing store"
        hint = f"most often that disk ran full ({free}); free some space and run it again"
    return f"{folder}: structure-from-motion's process died ({how}) before it finished; nothing was written ({hint})"


def _in_child(folder: Path, names: list[str], opts: SfmOptions, tmp: Path, progress: bool) -> dict:
    """:func:`_stages` in a process of its own (spawned: nothing of this one's threads or OpenMP
    runtimes in it), so that COLMAP's native aborts, its OpenMP runtime and its memory stay out of
    the fit's process; a process that dies is a RuntimeError with its exit code."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=CHILD, args=(send, str(folder), names, asdict(opts), str(tmp), progress),
                       name="sdfrecon-sfm", daemon=True)
    proc.start()
    send.close()
    try:
        try:
            msg = recv.recv()
        except EOFError:
            msg = None
        proc.join()
    finally:
        if proc.is_alive():  # interrupted here: the child goes too
            proc.terminate()
            proc.join(5)
        recv.close()
    if msg is None:
        raise RuntimeError(_died(folder, proc.exitcode, tmp))
    if msg[0] == "config":
        raise ConfigError(msg[1], msg[2])
    if msg[0] == "error":
        raise RuntimeError(f"{folder}: structure-from-motion failed: {msg[1]}")
    return msg[1]


def run_sfm(folder: str | Path, opts: SfmOptions | None = None, sfm_dir: str = "sfm", progress: bool = True,
            log: Callable[[str], None] | None = None) -> SfmResult:
    """Poses for the photos directly in ``folder`` (see the module docstring): the cached model in
    ``folder/sfm_dir`` when its key matches, else a new run in a process of its own. Raises
    ConfigError (``dataset.root``) for a folder with fewer than 3 photos, photos of different
    sizes, or too few registered; RuntimeError when that process fails or dies."""
    opts = opts or SfmOptions()
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError("dataset.root", f"not a directory: {folder}")
    names = list_photos(folder)
    if len(names) < 3:
        raise ConfigError("dataset.root", f"{folder}: {len(names)} photo(s) (.jpg/.jpeg/.png); structure-from-motion "
                          "needs at least 3, and 30 or more that overlap to cover an object")
    _check_sizes(folder, names)
    key = cache_key(folder, names, opts)
    dest = folder / sfm_dir
    meta_p = dest / "sfm.json"
    if meta_p.is_file():
        try:
            meta = json.loads(meta_p.read_text())
        except (OSError, ValueError):
            meta = {}
        if meta.get("key") == key and (dest / "sparse" / "0" / "images.bin").is_file():
            return SfmResult(dest / "sparse" / "0", names, list(meta["registered"]), dict(meta["seconds"]), True)

    tmp = Path(tempfile.mkdtemp(prefix=f".{Path(sfm_dir).name}.", dir=folder))
    try:
        facts = _in_child(folder, names, opts, tmp, progress)
        (tmp / "sfm.json").write_text(json.dumps({"key": key, **facts}, indent=1))
        registered, seconds = facts["registered"], facts["seconds"]
        if log is not None:
            log(f"SfM: {len(registered)} of {len(names)} photos registered, {facts['n_points3D']} points "
                f"({', '.join(f'{k} {v:.0f} s' for k, v in seconds.items())})")
        old = None
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{Path(sfm_dir).name}.old.", dir=folder))
            dest.rename(old / "sfm")
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp.rename(dest)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SfmResult(dest / "sparse" / "0", names, registered, seconds, False)
