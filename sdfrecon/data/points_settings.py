"""Settings of a point ``dataset`` node (``conf/dataset/*.yaml``), read by
:func:`sdfrecon.data.points.load_point_cloud`, one default each (those of the kind's YAML file):
:class:`PointDatasetSettings` (``name``, ``up``) with :class:`PointFileSettings` (``points``),
:class:`BunnySettings`, :class:`MeshPointsSettings` (``mesh``), :class:`ScenePointsSettings`
(``scene``) and :class:`ScanSettings` (``scan``). Frozen, checked on construction, unknown keys refused: see :mod:`sdfrecon.data.kinds`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.config.settings_base import require_number
from sdfrecon.data.kinds import MIN_POINTS, Vec3, _Kinds, _text, _vec3
from sdfrecon.data.settings import MeshCameraSettings, check_mesh_and_cameras


@dataclass(frozen=True)
class PointDatasetSettings(_Kinds):
    """What every point dataset has: ``name`` (the run's subject; None: the kind) and ``up``, the
    up axis of pictures (a 3-vector or an axis name; the bunny and the cow are y-up)."""

    name: str | None = None
    up: Vec3 = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        self._check_kind()
        if self.name is not None:
            set_frozen(self, "name", str(self.name))
        set_frozen(self, "up", _vec3(self.up, "dataset.up"))


SPLIT_MODES = ("alternate", "none")


@dataclass(frozen=True)
class PointFileSettings(PointDatasetSettings):
    """``kind: points`` (``conf/dataset/points.yaml``): points read from ``path`` by
    :func:`sdfrecon.data.scan_io.read_scan` (.npy, .npz with array ``key`` — null: ``points`` or
    ``verts`` —, .ply, .xyz/.txt/.pts with ``columns`` — null: by their count —, .las/.laz, .e57),
    with the sensor origins the file holds or one static ``sensor`` position (world units; null:
    none); ``split`` alternate trains on [::2] and holds out [1::2], none evaluates on the training
    points."""

    kind: str = "points"
    path: str | None = None
    key: str | None = None
    split: str = "alternate"
    columns: str | None = None
    sensor: Vec3 | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        set_frozen(self, "key", _text("dataset.key", self.key, nullable=True))
        set_frozen(self, "columns", _text("dataset.columns", self.columns, nullable=True))
        if self.sensor is not None:
            set_frozen(self, "sensor", _vec3(self.sensor, "dataset.sensor"))
        if self.split not in SPLIT_MODES:
            raise ConfigError("dataset.split", f"unknown split {self.split!r}; expected alternate or none")


@dataclass(frozen=True)
class BunnySettings(PointFileSettings):
    """``kind: bunny`` (``conf/dataset/bunny.yaml``): the assignment's point cloud."""

    kind: str = "bunny"
    name: str | None = "bunny"
    path: str | None = "../shared/data/bunny_pointcloud.npz"
    key: str | None = "verts"


@dataclass(frozen=True)
class _SampledPointsSettings(PointDatasetSettings):
    """Points sampled on a surface: ``n_points`` training points (at least :data:`MIN_POINTS`) and
    ``n_held_out`` drawn independently for evaluation, with their normals when ``use_normals``."""

    n_points: int = 5000
    n_held_out: int = 5000
    use_normals: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        require_int("dataset.n_points", self.n_points, MIN_POINTS)
        require_int("dataset.n_held_out", self.n_held_out, 1)
        require_flags(self, "dataset.")


@dataclass(frozen=True)
class MeshPointsSettings(_SampledPointsSettings):
    """``kind: mesh`` (``conf/dataset/mesh.yaml``): points on the mesh at ``path`` (a mesh file or
    ``procedural:<name>``), which is the ground truth."""

    kind: str = "mesh"
    path: str | None = "../shared/data/cow.obj"


@dataclass(frozen=True)
class ScenePointsSettings(_SampledPointsSettings):
    """``kind: scene`` (``conf/dataset/scene.yaml``): points on the analytic scene's surface
    (``scene=…``), whose exact SDF is the ground truth."""

    kind: str = "scene"
    up: Vec3 = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class ScanSettings(PointDatasetSettings):
    """``kind: scan`` (``conf/dataset/scan.yaml``): a simulated depth scan of the mesh at ``path``
    (a mesh file or ``procedural:<name>``; the ground truth) by
    :func:`sdfrecon.data.scan_capture.simulate_scan`: VTK depth buffers from ``camera`` (the
    ``mesh_views`` camera block: a Fibonacci band or a ring of ``n_views`` depth images of
    ``width × height``), ``noise`` along each ray (std, a fraction of the diagonal), returns beyond
    ``max_incidence_deg`` lost. The scan is written as a ``format`` file (ply or xyz; with each
    point's sensor origin when ``origins``, else bare x y z as many scanners export) under
    ``cache_dir`` (null: ``~/.cache/sdfrecon/scans``) and read back as a user's scan would be;
    ``n_held_out`` points sampled uniformly on the mesh score completeness over the whole truth."""

    kind: str = "scan"
    path: str | None = None
    camera: MeshCameraSettings = field(default_factory=lambda: MeshCameraSettings(n_views=6))
    noise: float = 0.002
    max_incidence_deg: float = 80.0
    origins: bool = True
    format: str = "ply"
    n_held_out: int = 5000
    cache_dir: str | None = None
    up: Vec3 = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_mesh_and_cameras(self, "the depth cameras to scan the mesh from")
        set_frozen(self, "noise", require_number("dataset.noise", self.noise, hint="a fraction of the diagonal"))
        set_frozen(self, "max_incidence_deg", require_number("dataset.max_incidence_deg", self.max_incidence_deg,
                                                             0.0, 90.0, open_low=True))
        if self.format not in SCAN_FORMATS:
            raise ConfigError("dataset.format", f"unknown scan format {self.format!r}; expected one of {SCAN_FORMATS}")
        require_int("dataset.n_held_out", self.n_held_out, 1)
        require_flags(self, "dataset.")
        set_frozen(self, "cache_dir", _text("dataset.cache_dir", self.cache_dir, nullable=True))


SCAN_FORMATS = ("ply", "xyz")

PointDatasetSettings.KINDS = {c.kind: c for c in (  # type: ignore[misc]
    BunnySettings, PointFileSettings, MeshPointsSettings, ScenePointsSettings, ScanSettings)}
PointDatasetSettings.EXPECTED = "dataset kind {kind!r}; expected bunny, points, mesh, scene or scan"
