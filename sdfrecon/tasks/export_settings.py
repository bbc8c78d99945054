"""The ``task`` node of ``task=export`` (``conf/task/export.yaml``) as one frozen object:
:class:`ExportTaskSettings` with its :class:`ExportCleanSettings` (``task.clean``),
:class:`ExportTextureSettings` (``task.texture``) and :class:`ExportViewSettings` (``task.views``).
Every class checks its values on construction and refuses unknown keys, raising
:class:`~sdfrecon.config.errors.ConfigError` with the full key."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.config.root import to_plain
from sdfrecon.config.settings_base import Node, require_number
from sdfrecon.tasks.fit_settings import nested


@dataclass(frozen=True)
class ExportCleanSettings(Node):
    """``task.clean``, applied in this order: ``visible_only`` drops the faces none of whose
    vertices a training camera sees (inside its image and in front of it) within the bounding
    sphere (image runs only); ``min_component_frac`` drops the connected components whose area is
    below this fraction of the largest's (0: keep all; 1: the largest alone); ``decimate_faces``
    decimates to about that many faces (VTK's quadric decimation; null: no decimation)."""

    NODE: ClassVar[str] = "task.clean"

    min_component_frac: float = 0.0
    visible_only: bool = False
    decimate_faces: int | None = None

    def __post_init__(self) -> None:
        set_frozen(self, "min_component_frac", require_number(
            "task.clean.min_component_frac", self.min_component_frac, 0.0, 1.0,
            hint="a fraction of the largest component's area; 0 keeps every component"))
        require_flags(self, "task.clean.")
        if self.decimate_faces is not None:
            require_int("task.clean.decimate_faces", self.decimate_faces, 4)


@dataclass(frozen=True)
class ExportTextureSettings(Node):
    """``task.texture`` (image runs): with ``enabled``, a UV atlas (xatlas) and a ``size`` ×
    ``size`` texture baked from the colour net, charts ``padding`` texels apart, written as
    ``textured.obj`` + ``.mtl`` + ``.png`` and ``textured.glb`` (the texture embedded)."""

    NODE: ClassVar[str] = "task.texture"

    enabled: bool = True
    size: int = 1024
    padding: int = 2

    def __post_init__(self) -> None:
        require_flags(self, "task.texture.")
        require_int("task.texture.size", self.size, 16)
        if self.size > 16384:
            raise ConfigError("task.texture.size", f"must be ≤ 16384 texels, got {self.size}")
        require_int("task.texture.padding", self.padding, 0)


VIEW_PATHS = ("orbit", "cameras", "train", "dataset")
"""The camera paths ``task.views.path`` names: a ring, the run's held-out cameras, its training
cameras, the cameras of another dataset (``task.views.dataset``)."""

VIDEO_KINDS = ("gif", "mp4", "both", "none")
"""What ``task.views.video`` writes of each kind's frames besides the PNGs."""


@dataclass(frozen=True)
class ExportViewSettings(Node):
    """``task.views`` (image runs): with ``enabled``, new views rendered by the run's volume
    renderer along ``path``: ``orbit``, ``frames`` cameras evenly spaced in azimuth on a ring
    around the bounding sphere's centre, raised ``elevation_deg`` degrees towards the dataset's up,
    at the training cameras' mean distance times ``radius_factor``, with their field of view,
    ``resolution`` pixels square; ``cameras`` (``train``): the run's own held-out (training)
    cameras as its dataset has them, each its size and intrinsics; ``dataset``: every camera of
    the dataset config node ``dataset`` (any layout the loaders read, e.g. ``{kind: nerf_synthetic,
    root: DIR, split: test}``), taken into the run's frame through the input's world, so a capture
    of the same object in the same world gives its own views (``frames``, ``elevation_deg``,
    ``radius_factor`` and ``resolution`` are the orbit's alone). Each of ``rgb``, ``depth`` and
    ``normals`` is written as a PNG a frame and, by ``video``, a GIF and/or an MP4 (H.264, the
    ffmpeg that imageio-ffmpeg bundles) at ``fps`` frames a second."""

    NODE: ClassVar[str] = "task.views"

    enabled: bool = False
    path: str = "orbit"
    frames: int = 24
    elevation_deg: float = 30.0
    radius_factor: float = 1.0
    resolution: int = 256
    rgb: bool = True
    depth: bool = True
    normals: bool = True
    fps: float = 12.0
    video: str = "both"
    dataset: Any = None

    def __post_init__(self) -> None:
        require_flags(self, "task.views.")
        if self.path not in VIEW_PATHS:
            raise ConfigError("task.views.path", f"must be one of {', '.join(VIEW_PATHS)}, got {self.path!r}")
        if self.video not in VIDEO_KINDS:
            raise ConfigError("task.views.video", f"must be one of {', '.join(VIDEO_KINDS)}, got {self.video!r}")
        if self.path == "dataset":
            d = to_plain(self.dataset)
            if not isinstance(d, Mapping) or not d.get("kind"):
                raise ConfigError("task.views.dataset", "path=dataset takes its cameras from a dataset config with a "
                                  "kind, e.g. task.views.dataset={kind:nerf_synthetic,root:DIR,split:test}; "
                                  f"got {d!r}")
            set_frozen(self, "dataset", dict(d))
        elif self.dataset is not None:
            raise ConfigError("task.views.dataset", f"is given but task.views.path={self.path}: set path=dataset "
                              "to render its cameras")
        require_int("task.views.frames", self.frames, 1)
        set_frozen(self, "elevation_deg", require_number(
            "task.views.elevation_deg", self.elevation_deg, -90.0, 90.0, open_low=True, open_high=True,
            hint="degrees above the ring's plane, towards the dataset's up"))
        set_frozen(self, "radius_factor", require_number(
            "task.views.radius_factor", self.radius_factor, open_low=True,
            hint="times the training cameras' mean distance to the bounding sphere's centre"))
        require_int("task.views.resolution", self.resolution, 8)
        if self.resolution > 4096:
            raise ConfigError("task.views.resolution", f"must be ≤ 4096 pixels, got {self.resolution}")
        set_frozen(self, "fps", require_number("task.views.fps", self.fps, open_low=True))
        if self.enabled and not (self.rgb or self.depth or self.normals):
            raise ConfigError("task.views", "enabled with rgb, depth and normals all false: nothing to render")


@dataclass(frozen=True)
class ExportTaskSettings(Node):
    """``task=export``: mesh a finished run's SDF again at ``resolution`` points per axis over its
    box (fit_images: the bounding sphere's cube scaled by ``box``; fit_points: the run's own
    ``task.mesh.box`` in network units, scaled by ``box``) in tiles of at most ``tile`` grid cells
    a side (a multiple of ``block``; bounded memory: :func:`~sdfrecon.geometry.meshing.extract_tiled`); ``block`` and
    ``skip_factor`` as in training; ``fill_cavities`` meshes closed bubbles inside the solid as
    solid (within a tile). ``level``: ``auto`` (image runs with masks: the level whose silhouettes
    match the training masks, as in training; otherwise 0) or a number (the input's world units;
    0: the zero level). ``vertex_colors``: colour ``mesh.ply`` by the colour net (image runs).
    ``subject`` names the run directory only when the export is not placed under its run (a
    sweep)."""

    NODE: ClassVar[str] = "task"

    name: str = "export"
    subject: str | None = None
    resolution: int = 256
    level: str | float = "auto"
    box: float = 1.0
    tile: int = 256
    block: int = 8
    skip_factor: float = 1.5
    fill_cavities: bool = True
    vertex_colors: bool = True
    clean: ExportCleanSettings = field(default_factory=ExportCleanSettings)
    texture: ExportTextureSettings = field(default_factory=ExportTextureSettings)
    views: ExportViewSettings = field(default_factory=ExportViewSettings)

    def __post_init__(self) -> None:
        if self.name != "export":
            raise ConfigError("task.name", f"expected export, got {self.name!r}")
        require_int("task.resolution", self.resolution, 8)
        if self.level != "auto":
            set_frozen(self, "level", require_number("task.level", self.level, -1e3, 1e3,
                                                     hint="or auto: the level the training masks' silhouettes give"))
        set_frozen(self, "box", require_number("task.box", self.box, open_low=True))
        require_int("task.tile", self.tile, 16)
        require_int("task.block", self.block, 1)
        if self.tile % self.block:
            raise ConfigError("task.tile", f"must be a multiple of task.block ({self.block}) so that tiles "
                              f"and blocks share their faces, got {self.tile}")
        set_frozen(self, "skip_factor", require_number("task.skip_factor", self.skip_factor, 1.0,
                                                       hint="≥ 1: 1 is exact for a true SDF"))
        require_flags(self, "task.")
        nested(self, "clean", ExportCleanSettings)
        nested(self, "texture", ExportTextureSettings)
        nested(self, "views", ExportViewSettings)
