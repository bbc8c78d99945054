"""Settings of a multi-view ``dataset`` node (``conf/dataset/*.yaml``), one default each: those of the
kind's YAML file, so a caller that leans on a default loads what the app loads.

Multi-view (image) datasets, read by :func:`sdfrecon.data.split.load_multiview`: every kind shares
:class:`MultiViewSettings` (``name``, ``background``, the view split ``n_views`` / ``eval_views`` /
``view_seed``, the ground truth ``gt_mesh`` / ``n_gt_points``, and ``up``) and adds its own keys:
:class:`SyntheticSettings` (an analytic scene rendered by the sphere tracer),
:class:`MeshViewsSettings` (a mesh rendered by VTK: :class:`MeshCameraSettings`,
:class:`MeshRenderOptions`), and the captures read from disk, :class:`CaptureSettings` (``root``,
``size``, ``cache``, ``cache_dir``): :class:`NerfSyntheticSettings`, :class:`DtuSettings`,
:class:`NerfstudioSettings`, :class:`ColmapSettings` and :class:`PhotosSettings` (photos posed by
structure-from-motion). The point datasets' settings are in
:mod:`sdfrecon.data.points_settings`; what both families share (one class per ``kind``, the value
checks, :func:`~sdfrecon.data.kinds.as_settings`, and how every class checks its values, refuses
unknown keys and reads a node) in :mod:`sdfrecon.data.kinds`.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import InitVar, dataclass, field, fields
from typing import Any

import numpy as np

from sdfrecon.config.errors import ConfigError, require_flags, require_int, require_known, set_frozen
from sdfrecon.config.root import to_plain
from sdfrecon.data.environment import ENVIRONMENTS
from sdfrecon.data.kinds import MIN_POINTS, Vec3, _Kinds, _names, _text, _vec3
from sdfrecon.data.layout_checks import _background, check_holdout_every, check_size
from sdfrecon.data.nerf_synthetic import EVAL_SPLITS, SPLITS
from sdfrecon.data.scene_bounds import BOUND_MARGIN, check_center, check_margin, check_radius
from sdfrecon.data.sfm import SfmOptions
from sdfrecon.geometry.camera_settings import CameraSettings, SphereCameraSettings, _count, _real

MESH_CAMERA_KINDS = ("fibonacci", "ring")


# -- multi-view datasets ------------------------------------------------------------------------

@dataclass(frozen=True)
class MultiViewSettings(_Kinds):
    """What every multi-view dataset has. ``name``: the run's subject (None: the loader's);
    ``background``: RGB in [0, 1] behind the object; the split (see
    :func:`~sdfrecon.data.view_selection.select_views`): ``n_views`` training views (``all`` or a
    count), ``eval_views`` (a count spread evenly, a list of indices, or ``holdout``: the
    dataset's own held-out frames) and ``view_seed``; ``gt_mesh`` (a mesh file or
    ``procedural:<name>`` in the input's world) sampled at ``n_gt_points`` points for Chamfer /
    F-score; ``up``: the up axis of turntables and pictures (a 3-vector, or an axis name);
    ``plain_background``: where the views have no masks, take them from a plain background
    (:mod:`sdfrecon.data.plain_background`): ``auto`` where the views' borders show one colour,
    ``true`` (an error where they do not) or ``false`` (fit without masks, the background learned)."""

    name: str | None = None
    background: Vec3 = (1.0, 1.0, 1.0)
    n_views: int | str = "all"
    eval_views: int | str | tuple[int, ...] = 10
    view_seed: int = 0
    gt_mesh: str | None = None
    n_gt_points: int = 50000
    up: Vec3 = (0.0, 0.0, 1.0)
    plain_background: bool | str = "auto"

    def __post_init__(self) -> None:
        self._check_kind()
        if not (isinstance(self.plain_background, bool) or self.plain_background == "auto"):
            raise ConfigError("dataset.plain_background", f"expected auto, true or false, got {self.plain_background!r}")
        if self.name is not None:
            set_frozen(self, "name", str(self.name))
        set_frozen(self, "background", _background(self.background))
        nv = self.n_views
        if nv != "all" and (isinstance(nv, bool) or not isinstance(nv, int) or nv < 1):
            raise ConfigError("dataset.n_views", f"expected a positive integer or 'all', got {nv!r}")
        ev = self.eval_views
        if isinstance(ev, (list, tuple)) and all(isinstance(i, int) and not isinstance(i, bool) for i in ev):
            set_frozen(self, "eval_views", tuple(ev))
        elif ev != "holdout" and (isinstance(ev, bool) or not isinstance(ev, int) or ev < 0):
            raise ConfigError("dataset.eval_views", f"expected a count, a list of view indices or 'holdout', "
                              f"got {ev!r}")
        if isinstance(self.view_seed, bool) or not isinstance(self.view_seed, int):
            raise ConfigError("dataset.view_seed", f"must be an integer, got {self.view_seed!r}")
        set_frozen(self, "gt_mesh", _text("dataset.gt_mesh", self.gt_mesh, nullable=True))
        _count("dataset.n_gt_points", self.n_gt_points)
        require_flags(self, "dataset.")  # every kind's flags (use_masks, cache, …)
        set_frozen(self, "up", _vec3(self.up, "dataset.up"))

    def eval_views_for(self, holdout: list[int], source: str) -> int | list[int]:
        """``eval_views`` for :func:`~sdfrecon.data.view_selection.select_views`: ``holdout`` becomes
        the dataset's held-out frames (``holdout``; none: a ConfigError naming ``source``)."""
        ev = self.eval_views
        if ev == "holdout":
            if not holdout:
                raise ConfigError("dataset.eval_views", f"{source}: the dataset holds out no views; "
                                  "give a count or a list of indices")
            return list(holdout)
        return list(ev) if isinstance(ev, tuple) else ev  # type: ignore[return-value]


#: where a rendered dataset's bounding sphere comes from: ``views``, what a capture has (the
#: training masks' visual hull, or without masks the sphere all cameras see:
#: :func:`sdfrecon.data.visual_hull.bound_from_views`); ``truth``, the scene's or the mesh's own
#: extent (the benchmarks before issue 31: help no capture has)
BOUNDS = ("views", "truth")


def _bound_choice(value: object) -> None:
    if value not in BOUNDS:
        raise ConfigError("dataset.bound", f"expected {' or '.join(BOUNDS)}, got {value!r}")


@dataclass(frozen=True)
class SyntheticSettings(MultiViewSettings):
    """``kind: synthetic`` (``conf/dataset/synthetic.yaml``): the scene (``scene=…``) rendered by
    the sphere tracer from ``camera`` (required: the YAML takes its ring from the scene's
    ``view``; a :class:`~sdfrecon.geometry.camera_settings.CameraSettings`, ``kind: sphere`` unless given), Lambert
    shading with ``ambient`` (in [0, 1]) under a light towards ``light_dir``; ``environment``
    (null or ``sky``) replaces the background; ``use_masks`` false drops the hit masks;
    ``bound`` (:data:`BOUNDS`) and ``bound_margin`` the bounding sphere; ``supersample`` k traces k×k rays a
    pixel and averages them (anti-aliased edges, soft masks; 1: one ray a pixel);
    ``n_gt_points`` samples of the exact surface are the ground truth."""

    kind: str = "synthetic"
    camera: CameraSettings | None = None
    light_dir: Vec3 = (0.4, 0.3, 1.0)
    ambient: float = 0.3
    environment: str | None = None
    use_masks: bool = True
    bound: str = "views"
    bound_margin: float = BOUND_MARGIN
    supersample: int = 1
    eval_views: int | str | tuple[int, ...] = 5
    n_gt_points: int = 20000

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.camera is None:
            raise ConfigError("dataset.camera", "missing: the cameras to render the scene from")
        if not isinstance(self.camera, CameraSettings):
            set_frozen(self, "camera", SphereCameraSettings.from_config(self.camera, "dataset.camera"))
        set_frozen(self, "light_dir", _vec3(self.light_dir, "dataset.light_dir"))
        a = self.ambient
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 <= a <= 1.0:
            raise ConfigError("dataset.ambient", f"must be a number in [0, 1], got {a!r}")
        set_frozen(self, "ambient", float(a))
        env = self.environment
        if env is not None and (not isinstance(env, str) or env not in ENVIRONMENTS):
            raise ConfigError("dataset.environment", f"expected null or one of {sorted(ENVIRONMENTS)}, got {env!r}")
        _bound_choice(self.bound)
        set_frozen(self, "bound_margin", check_margin(self.bound_margin))
        require_int("dataset.supersample", self.supersample, 1)
        require_int("dataset.n_gt_points", self.n_gt_points, MIN_POINTS)


@dataclass
class MeshRenderOptions:
    """How :func:`~sdfrecon.data.mesh_views.render_mesh_views` shades a mesh (the shading keys of
    ``conf/dataset/mesh_views.yaml``). ``color``: material RGB in [0, 1] (ignored where the mesh
    has vertex colours and ``vertex_colors`` is on); Phong coefficients ``ambient``, ``diffuse``,
    ``specular`` (white highlights) and ``specular_power``; ``light_dir``: direction *towards* the
    key light in the ``(a, b, up)`` frame of ``up`` (see ``cameras._up_frame``; (0.4, 0.3, 1.0):
    from above), ``fill_intensity``: the opposite fill light's intensity (the key's is 1);
    ``smooth_shading``: interpolate point normals (else flat triangles); ``supersample``:
    sub-samples per pixel side; ``background``: RGB in [0, 1]; ``up``: the up axis (name or
    3-vector)."""

    color: Vec3 = (0.8, 0.55, 0.35)
    ambient: float = 0.2
    diffuse: float = 0.8
    specular: float = 0.3
    specular_power: float = 20.0
    light_dir: Vec3 = (0.4, 0.3, 1.0)
    fill_intensity: float = 0.5
    smooth_shading: bool = False
    vertex_colors: bool = True
    supersample: int = 3
    background: Vec3 = (1.0, 1.0, 1.0)
    up: Vec3 = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        self.color = _background(self.color, "dataset.color")
        self.background = _background(self.background)
        for name in ("ambient", "diffuse", "specular", "fill_intensity"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= float(v) <= 10.0:
                raise ConfigError(f"dataset.{name}", f"expected a number in [0, 10], got {v!r}")
            setattr(self, name, float(v))
        sp = self.specular_power
        if isinstance(sp, bool) or not isinstance(sp, (int, float)) or not 0.0 < float(sp) <= 1000.0:
            raise ConfigError("dataset.specular_power", f"expected a number in (0, 1000], got {sp!r}")
        self.specular_power = float(sp)
        ss = self.supersample
        if isinstance(ss, bool) or not isinstance(ss, (int, np.integer)) or not 1 <= int(ss) <= 8:
            raise ConfigError("dataset.supersample", f"expected an integer in [1, 8], got {ss!r}")
        self.supersample = int(ss)
        self.light_dir = _vec3(self.light_dir, "dataset.light_dir")
        self.up = _vec3(self.up, "dataset.up")
        require_flags(self, "dataset.")


@dataclass(frozen=True)
class MeshCameraSettings:
    """``dataset.camera`` of ``kind: mesh_views``: ``n_views`` cameras of ``width × height``
    pixels, horizontal field of view ``fov_deg`` (degrees), all looking at the centre of the
    mesh's bounding box from ``radius_factor`` half-diagonals (3: with 40° the bounding sphere
    just fits). ``kind: fibonacci``: a Fibonacci spiral within ``min_elevation_deg …
    max_elevation_deg`` (degrees from the plane perpendicular to ``up``); ``kind: ring``: evenly in
    azimuth at ``elevation_deg``, from ``start_azimuth_deg``. Defaults: ``conf/dataset/mesh_views.yaml``."""

    kind: str = "fibonacci"
    n_views: int = 70
    width: int = 128
    height: int = 128
    fov_deg: float = 40.0
    radius_factor: float = 3.0
    min_elevation_deg: float = -90.0
    max_elevation_deg: float = 90.0
    elevation_deg: float = 30.0
    start_azimuth_deg: float = 0.0
    where: InitVar[str] = "dataset.camera"

    def __post_init__(self, where: str) -> None:
        if not isinstance(self.kind, str) or self.kind not in MESH_CAMERA_KINDS:
            raise ConfigError(f"{where}.kind", f"unknown camera kind {self.kind!r}; expected one of "
                              f"{MESH_CAMERA_KINDS}")
        for name in ("n_views", "width", "height"):
            _count(f"{where}.{name}", getattr(self, name))
        for name in ("fov_deg", "radius_factor", "min_elevation_deg", "max_elevation_deg", "elevation_deg",
                     "start_azimuth_deg"):
            set_frozen(self, name, _real(f"{where}.{name}", getattr(self, name)))
        if not 0.0 < self.fov_deg < 180.0:
            raise ConfigError(f"{where}.fov_deg", f"must be in (0, 180) degrees, got {self.fov_deg}")
        if self.radius_factor <= 1.0:
            raise ConfigError(f"{where}.radius_factor", "must exceed 1 (the cameras must be outside the "
                              f"bounding sphere), got {self.radius_factor}")
        if not -90.0 <= self.elevation_deg <= 90.0:
            raise ConfigError(f"{where}.elevation_deg", f"must be in [-90, 90], got {self.elevation_deg}")
        lo, hi = self.min_elevation_deg, self.max_elevation_deg
        if not -90.0 <= lo <= hi <= 90.0:
            raise ConfigError(f"{where}.min_elevation_deg", f"need -90 ≤ min_elevation_deg ≤ "
                              f"max_elevation_deg ≤ 90, got {lo}, {hi}")

    @classmethod
    def from_config(cls, cfg: Any, where: str = "dataset.camera") -> "MeshCameraSettings":
        """Build from a camera block (a dict or DictConfig); unknown keys are refused."""
        cfg = to_plain(cfg)
        if not isinstance(cfg, Mapping):
            raise ConfigError(where, f"expected a mapping, got {cfg!r}")
        require_known(where, cfg, _names(cls))
        return cls(**cfg, where=where)


_SHADING = tuple(f.name for f in fields(MeshRenderOptions))


@dataclass(frozen=True)
class MeshViewsSettings(MultiViewSettings):
    """``kind: mesh_views`` (``conf/dataset/mesh_views.yaml``): the mesh at ``path`` (a mesh file
    or ``procedural:<name>``; required) rendered by VTK from ``camera``, shaded as
    :class:`MeshRenderOptions` (whose defaults these are), the bounding sphere by ``bound``
    (:data:`BOUNDS`) widened by ``bound_margin``; renders cached under ``cache_dir`` (null:
    ``~/.cache/sdfrecon/multiview``) when ``cache``. The mesh is the ground truth."""

    kind: str = "mesh_views"
    path: str | None = None
    camera: MeshCameraSettings = field(default_factory=MeshCameraSettings)
    color: Vec3 = MeshRenderOptions.color
    vertex_colors: bool = MeshRenderOptions.vertex_colors
    ambient: float = MeshRenderOptions.ambient
    diffuse: float = MeshRenderOptions.diffuse
    specular: float = MeshRenderOptions.specular
    specular_power: float = MeshRenderOptions.specular_power
    light_dir: Vec3 = MeshRenderOptions.light_dir
    fill_intensity: float = MeshRenderOptions.fill_intensity
    smooth_shading: bool = MeshRenderOptions.smooth_shading
    supersample: int = MeshRenderOptions.supersample
    bound: str = "views"
    bound_margin: float = BOUND_MARGIN
    cache: bool = True
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_mesh_and_cameras(self, "the cameras to render the mesh from")
        self.render_options()  # checks the shading
        set_frozen(self, "bound_margin", check_margin(self.bound_margin))
        _bound_choice(self.bound)
        set_frozen(self, "cache_dir", _text("dataset.cache_dir", self.cache_dir, nullable=True))

    def render_options(self) -> MeshRenderOptions:
        """The shading of these settings (with ``background`` and ``up``)."""
        return MeshRenderOptions(**{k: getattr(self, k) for k in _SHADING})


def check_mesh_and_cameras(s: Any, cameras: str) -> None:
    """Check a mesh dataset's ``path`` (required) and read its ``camera`` block (``cameras``: what they are)."""
    if s.path is None or s.path == "???":
        raise ConfigError("dataset.path", "missing: a mesh file (.ply/.obj/.stl/.vtk) or procedural:<name>")
    set_frozen(s, "path", str(s.path))
    if s.camera is None:
        raise ConfigError("dataset.camera", f"missing: {cameras}")
    set_frozen(s, "camera", s.camera if isinstance(s.camera, MeshCameraSettings) else MeshCameraSettings.from_config(s.camera))


@dataclass(frozen=True)
class CaptureSettings(MultiViewSettings):
    """What the captures read from disk share: the directory ``root`` (relative to the working
    directory or the project root; required), views resized to ``size`` pixels wide (null: the
    original size), decoded views cached under ``cache_dir`` (null: ``~/.cache/sdfrecon/multiview``)
    when ``cache``."""

    root: str | None = None
    size: int | None = 128
    cache: bool = True
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_size(self.size)
        set_frozen(self, "cache_dir", _text("dataset.cache_dir", self.cache_dir, nullable=True))


@dataclass(frozen=True)
class NerfSyntheticSettings(CaptureSettings):
    """``kind: nerf_synthetic`` (``conf/dataset/nerf_synthetic.yaml``; ``lego.yaml`` on top):
    ``transforms_<split>.json`` trained on; ``eval_split`` (auto, test, val, holdout) evaluated on,
    or every ``holdout_every``-th train frame; the bounding sphere ``bound_center``,
    ``bound_radius`` (world units); ``use_masks`` false drops the alpha masks (the images stay
    composited onto ``background``: a capture without masks, whose background a fit must learn)."""

    kind: str = "nerf_synthetic"
    split: str = "train"
    eval_split: str = "auto"
    holdout_every: int = 10
    bound_center: Vec3 = (0.0, 0.0, 0.0)
    bound_radius: float = 1.5
    eval_views: int | str | tuple[int, ...] = "holdout"
    use_masks: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.split not in SPLITS:
            raise ConfigError("dataset.split", f"expected one of {SPLITS}, got {self.split!r}")
        if self.eval_split not in EVAL_SPLITS:
            raise ConfigError("dataset.eval_split", f"expected one of {EVAL_SPLITS}, got {self.eval_split!r}")
        check_holdout_every(self.holdout_every)
        set_frozen(self, "bound_center", check_center(self.bound_center, nullable=False))
        set_frozen(self, "bound_radius", check_radius(self.bound_radius, nullable=False))


@dataclass(frozen=True)
class DtuSettings(CaptureSettings):
    """``kind: dtu`` (``conf/dataset/dtu.yaml``): the IDR / NeuS layout, cameras from
    ``cameras_file``, ``mask/`` used when ``use_masks``, trained in the unit sphere of
    ``scale_mat`` (``bound_radius`` in that frame)."""

    kind: str = "dtu"
    size: int | None = 200
    use_masks: bool = True
    cameras_file: str = "cameras_sphere.npz"
    bound_radius: float = 1.0
    eval_views: int | str | tuple[int, ...] = 6
    up: Vec3 = (0.0, -1.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        _text("dataset.cameras_file", self.cameras_file)
        set_frozen(self, "bound_radius", check_radius(self.bound_radius, nullable=False))


@dataclass(frozen=True)
class _SparseCaptureSettings(CaptureSettings):
    """Captures whose bounds are estimated (nerfstudio, COLMAP): ``bound_center`` /
    ``bound_radius`` in the capture's world (null: from the sparse points, else from the cameras,
    the radius then the median camera distance / ``camera_ratio``); every ``holdout_every``-th
    frame held out."""

    bound_center: Vec3 | None = None
    bound_radius: float | None = None
    camera_ratio: float = 2.5
    holdout_every: int = 8
    eval_views: int | str | tuple[int, ...] = "holdout"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.bound_center is not None:
            set_frozen(self, "bound_center", check_center(self.bound_center))
        if self.bound_radius is not None:
            set_frozen(self, "bound_radius", check_radius(self.bound_radius))
        set_frozen(self, "camera_ratio", _real("dataset.camera_ratio", self.camera_ratio, positive=True))
        check_holdout_every(self.holdout_every)


@dataclass(frozen=True)
class NerfstudioSettings(_SparseCaptureSettings):
    """``kind: nerfstudio`` (``conf/dataset/nerfstudio.yaml``): ``root/<transforms>``."""

    kind: str = "nerfstudio"
    transforms: str = "transforms.json"

    def __post_init__(self) -> None:
        super().__post_init__()
        _text("dataset.transforms", self.transforms)


@dataclass(frozen=True)
class ColmapSettings(_SparseCaptureSettings):
    """``kind: colmap`` (``conf/dataset/colmap.yaml``): the model in ``sparse_dir``, images in
    ``images_dir``, masks in ``masks_dir`` (null: none, or the images' alpha)."""

    kind: str = "colmap"
    sparse_dir: str = "sparse/0"
    images_dir: str = "images"
    masks_dir: str | None = None
    up: Vec3 = (0.0, -1.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        _text("dataset.sparse_dir", self.sparse_dir)
        _text("dataset.images_dir", self.images_dir)
        _text("dataset.masks_dir", self.masks_dir, nullable=True)


@dataclass(frozen=True)
class PhotosSettings(_SparseCaptureSettings):
    """``kind: photos`` (``conf/dataset/photos.yaml``): the photos directly in ``root`` (JPEG/PNG,
    one size), posed by structure-from-motion (``sfm``: :class:`~sdfrecon.data.sfm.SfmOptions`;
    the model cached in ``root/sfm_dir``), masks in ``masks_dir`` (relative to ``root``; null: none)."""

    kind: str = "photos"
    sfm_dir: str = "sfm"
    masks_dir: str | None = None
    sfm: SfmOptions = field(default_factory=SfmOptions)
    up: Vec3 = (0.0, -1.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        _text("dataset.sfm_dir", self.sfm_dir)
        _text("dataset.masks_dir", self.masks_dir, nullable=True)
        if not isinstance(self.sfm, SfmOptions):
            node = to_plain(self.sfm)
            if not isinstance(node, Mapping):
                raise ConfigError("dataset.sfm", f"expected a mapping, got {self.sfm!r}")
            require_known("dataset.sfm", node, _names(SfmOptions))
            set_frozen(self, "sfm", SfmOptions(**node))


MultiViewSettings.KINDS = {c.kind: c for c in (  # type: ignore[misc]
    NerfSyntheticSettings, SyntheticSettings, MeshViewsSettings, DtuSettings, NerfstudioSettings, ColmapSettings,
    PhotosSettings)}
MultiViewSettings.EXPECTED = ("multi-view dataset kind {kind!r}; expected nerf_synthetic, synthetic, mesh_views, "
                              "dtu, nerfstudio, colmap or photos")
