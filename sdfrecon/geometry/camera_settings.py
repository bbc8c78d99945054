"""Camera settings from config: a ``camera`` node is read into :class:`CameraSettings` (one class
per ``kind``, the defaults of its YAML) and a scene's ``view`` node into :class:`ViewSettings`; both
check every value and refuse unknown keys, naming the key (``camera.fov_deg``,
``scene.view.width``). :func:`cameras_from_config` turns a node into cameras
(:class:`~sdfrecon.geometry.camera.Camera`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, fields
from typing import Any

from torch import Tensor

from sdfrecon.config.errors import ConfigError, require_known, set_frozen
from sdfrecon.config.root import to_plain
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.poses import axis_vector, fibonacci_poses, look_at, orbit_poses


def _count(key: str, value: object) -> int:
    """``value`` if it is a positive integer (not a bool), else a ConfigError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(key, f"must be a positive integer, got {value!r}")
    return value


def _real(key: str, value: object, positive: bool = False) -> float:
    """``value`` as a finite float (> 0 when ``positive``), not a bool; else a ConfigError."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) \
        and (value > 0 or not positive)
    if not ok:
        raise ConfigError(key, f"expected a finite {'positive ' if positive else ''}number, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def _point(key: str, value: object) -> tuple[float, float, float]:
    """``value`` as three finite floats (a point in world units), else a ConfigError."""
    try:
        p = tuple(float(x) for x in value)  # type: ignore[union-attr]
        ok = len(p) == 3 and all(math.isfinite(x) for x in p) and not isinstance(value, (str, bool))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(key, f"expected three finite numbers, got {value!r}")
    return p  # type: ignore[return-value]


@dataclass(frozen=True)
class ViewSettings:
    """A scene's default views (the ``scene.view`` node, which ``conf/camera/*.yaml`` and
    ``conf/dataset/synthetic.yaml`` interpolate): ``n_views`` cameras of ``width × height`` pixels
    with horizontal field of view ``fov_deg`` (degrees), on a ring of ``radius`` (world units)
    around ``target`` at ``elevation_deg`` (degrees above the plane perpendicular to ``up``, an
    axis name such as ``z`` or ``-y``, or a 3-vector). Defaults: ``conf/scene/torus.yaml``, the
    default scene. ``where`` is the node's key in errors (``scene.view.width``, ...)."""

    width: int = 256
    height: int = 256
    fov_deg: float = 60.0
    radius: float = 3.0
    elevation_deg: float = 30.0
    up: str | tuple[float, float, float] = "z"
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    n_views: int = 36
    where: InitVar[str] = "scene.view"

    def __post_init__(self, where: str) -> None:
        for name in ("width", "height", "n_views"):
            _count(f"{where}.{name}", getattr(self, name))
        fov = _real(f"{where}.fov_deg", self.fov_deg)
        if not 0.0 < fov < 180.0:
            raise ConfigError(f"{where}.fov_deg", f"must be in (0, 180) degrees, got {self.fov_deg!r}")
        set_frozen(self, "fov_deg", fov)
        set_frozen(self, "radius", _real(f"{where}.radius", self.radius, positive=True))
        set_frozen(self, "elevation_deg", _real(f"{where}.elevation_deg", self.elevation_deg))
        try:  # an axis name stays a name (the pose functions take either)
            axis_vector(self.up if isinstance(self.up, str) else list(self.up))
        except (ConfigError, TypeError, ValueError, RuntimeError):
            raise ConfigError(f"{where}.up", f"expected an axis name (x, y, z, optionally signed) or a "
                              f"non-zero 3-vector, got {self.up!r}") from None
        if not isinstance(self.up, str):
            set_frozen(self, "up", _point(f"{where}.up", self.up))
        set_frozen(self, "target", _point(f"{where}.target", self.target))

    @classmethod
    def from_config(cls, cfg: Any, where: str = "scene.view") -> "ViewSettings":
        """Build from a ``scene.view`` node (a dict or DictConfig); missing keys take the defaults,
        unknown keys are refused."""
        return cls(**_mapping(where, cfg, cls), where=where)


CAMERA_KINDS = ("orbit", "sphere", "fibonacci", "look_at")


@dataclass(frozen=True)
class CameraSettings(ViewSettings):
    """A ``camera`` node: ``kind`` picks the poses, the view fields (:class:`ViewSettings`) and
    ``focal`` (pixels; set, it wins over ``fov_deg``) the intrinsics.

    ``orbit``: ``n_views`` on a ring (``radius``, ``elevation_deg``, starting at
    ``start_azimuth_deg``); ``sphere`` and ``fibonacci``: a Fibonacci spiral over the band
    ``min_elevation_deg … max_elevation_deg`` (:func:`fibonacci_poses`); ``look_at``: one camera
    at ``eye``. Every kind takes every key (the ones its poses do not use are checked and
    ignored), so a kind can be switched on the command line. This class is the ``orbit`` kind with
    the defaults of ``conf/camera/orbit.yaml`` (its view from the default scene, ``torus``); the
    other kinds' classes (:data:`CAMERA_SETTINGS`) override the defaults their own YAML sets."""

    kind: str = "orbit"
    start_azimuth_deg: float = 0.0
    min_elevation_deg: float = -90.0
    max_elevation_deg: float = 90.0
    eye: tuple[float, float, float] = (3.0, 0.0, 1.5)
    focal: float | None = None
    where: InitVar[str] = "camera"

    def __post_init__(self, where: str) -> None:
        if self.kind != type(self).kind:  # (the class attribute: the kind's default)
            raise ConfigError(f"{where}.kind", f"expected {type(self).kind!r}, got {self.kind!r}")
        super().__post_init__(where)
        for name in ("start_azimuth_deg", "min_elevation_deg", "max_elevation_deg"):
            set_frozen(self, name, _real(f"{where}.{name}", getattr(self, name)))
        if not -90.0 <= self.min_elevation_deg <= self.max_elevation_deg <= 90.0:
            raise ConfigError(f"{where}.min_elevation_deg", f"need -90 ≤ min_elevation_deg ≤ max_elevation_deg "
                              f"≤ 90, got {self.min_elevation_deg}, {self.max_elevation_deg}")
        set_frozen(self, "eye", _point(f"{where}.eye", self.eye))
        if self.focal is not None:
            set_frozen(self, "focal", _real(f"{where}.focal", self.focal, positive=True))

    @classmethod
    def from_config(cls, cfg: Any, where: str = "camera") -> "CameraSettings":
        """Build from a ``camera`` node (a dict or DictConfig): the class of its ``kind`` (this
        class's kind when the node has none); missing keys take that kind's defaults, unknown keys
        are refused, errors name ``<where>.<key>``."""
        node = _mapping(where, cfg, CameraSettings)
        kind = node.get("kind", cls.kind)
        if not isinstance(kind, str) or kind not in CAMERA_SETTINGS:
            raise ConfigError(f"{where}.kind", f"unknown camera kind {kind!r}; expected orbit, sphere, "
                              "fibonacci or look_at")
        return CAMERA_SETTINGS[kind](**node, where=where)

    def poses(self) -> Tensor:
        """The camera-to-world matrices (n×4×4, float64, OpenCV axes) of this kind."""
        if self.kind == "orbit":
            return orbit_poses(self.n_views, self.radius, self.elevation_deg, self.up, list(self.target),
                               self.start_azimuth_deg)  # type: ignore[arg-type]
        if self.kind == "look_at":
            return look_at(list(self.eye), list(self.target), self.up)[None]
        return fibonacci_poses(self.n_views, self.radius, self.min_elevation_deg, self.max_elevation_deg,
                               self.up, list(self.target))


@dataclass(frozen=True)
class SphereCameraSettings(CameraSettings):
    """``kind: sphere``, with the defaults of ``conf/dataset/synthetic.yaml``'s camera block: 50
    views of 64² over the band −20° … 75°."""

    kind: str = "sphere"
    n_views: int = 50
    width: int = 64
    height: int = 64
    min_elevation_deg: float = -20.0
    max_elevation_deg: float = 75.0


@dataclass(frozen=True)
class FibonacciCameraSettings(CameraSettings):
    """``kind: fibonacci``: the whole view sphere unless a band is given (no YAML sets it)."""

    kind: str = "fibonacci"


@dataclass(frozen=True)
class LookAtCameraSettings(CameraSettings):
    """``kind: look_at``: one camera at ``eye`` (``conf/camera/look_at.yaml``)."""

    kind: str = "look_at"


#: each camera kind's settings class
CAMERA_SETTINGS: dict[str, type[CameraSettings]] = {
    "orbit": CameraSettings, "sphere": SphereCameraSettings, "fibonacci": FibonacciCameraSettings,
    "look_at": LookAtCameraSettings}


def _mapping(where: str, cfg: Any, cls: type) -> dict[str, Any]:
    """``cfg`` (a dict or DictConfig) as a plain dict whose keys are all fields of ``cls``."""
    cfg = to_plain(cfg)
    if not isinstance(cfg, Mapping):
        raise ConfigError(where, f"expected a mapping, got {cfg!r}")
    require_known(where, cfg, [f.name for f in fields(cls)])
    return dict(cfg)


def cameras_from_config(cfg: Any) -> list[Camera]:
    """Return the cameras a ``camera`` node describes (a dict, a DictConfig or
    :class:`CameraSettings`; see there for the kinds). Intrinsics come from ``focal`` (pixels)
    when set, else from ``fov_deg`` (horizontal); errors name ``camera.<key>``."""
    s = cfg if isinstance(cfg, CameraSettings) else CameraSettings.from_config(cfg)
    if s.focal is not None:
        return [Camera.from_focal(s.width, s.height, s.focal, p) for p in s.poses()]
    return [Camera.from_fov(s.width, s.height, s.fov_deg, p) for p in s.poses()]
