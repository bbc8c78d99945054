"""Settings of a point ``dataset`` node (``conf/dataset/*.yaml``), read by
:func:`sdfrecon.data.points.load_point_cloud`, one default each (those of the kind's YAML file):
:class:`PointDatasetSettings` (``name``, ``up``) with :class:`PointFileSettings` (``points``),
:class:`BunnySettings`, :class:`MeshPointsSettings` (``mesh``) and :class:`ScenePointsSettings`
(``scene``). Frozen, checked on construction, unknown keys refused: see :mod:`sdfrecon.data.kinds`.
"""
from __future__ import annotations

from dataclasses import dataclass

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.data.kinds import MIN_POINTS, Vec3, _Kinds, _text, _vec3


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
    """``kind: points`` (``conf/dataset/points.yaml``): points read from ``path`` (.npy, .npz
    with array ``key`` — null: ``points`` or ``verts`` —, .ply, .xyz); ``split`` alternate trains
    on [::2] and holds out [1::2], none evaluates on the training points."""

    kind: str = "points"
    path: str | None = None
    key: str | None = None
    split: str = "alternate"

    def __post_init__(self) -> None:
        super().__post_init__()
        set_frozen(self, "key", _text("dataset.key", self.key, nullable=True))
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


PointDatasetSettings.KINDS = {c.kind: c for c in (  # type: ignore[misc]
    BunnySettings, PointFileSettings, MeshPointsSettings, ScenePointsSettings)}
PointDatasetSettings.EXPECTED = "dataset kind {kind!r}; expected bunny, points, mesh or scene"
