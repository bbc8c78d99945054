"""The settings of the networks, one frozen class per config (``conf/model/<group>/<name>.yaml``):
``model.sdf`` (:class:`MlpSdfSettings` for ``assignment`` / ``geometric``, :class:`GridSdfSettings`,
:class:`HashGridSdfSettings`), ``model.color`` (:class:`ColorSettings`), ``model.density``
(:class:`VolSDFSettings`, :class:`NeuSSettings`, :class:`NeuSNaiveSettings`) and
``model.background`` (:class:`BackgroundSettings`).

Each class holds the one default of each of its keys and checks every value on construction,
raising :class:`~sdfrecon.config.errors.ConfigError` with the key (``model.color.hidden``, …). The networks'
constructors take their keyword defaults from these classes and build one, so a network built
in code and one built from the YAML are checked alike and agree on what an omitted key means.
Torch-free: :mod:`sdfrecon.config.schemas` derives the config schemas from these classes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from sdfrecon.config.errors import ConfigError, require_flags, require_int, set_frozen
from sdfrecon.config.root import to_plain
from sdfrecon.config.settings_base import Node, node_dict, require_number

#: the MLP's activations
ACTIVATIONS = ("relu", "softplus")
#: the MLP's initialisations
INITS = ("default", "geometric")
#: the backgrounds beyond the bounding sphere
BACKGROUND_KINDS = ("auto", "constant", "directional")


def _one_of(field: str, value: object, options: tuple[str, ...], what: str = "") -> str:
    if not isinstance(value, str) or value not in options:
        raise ConfigError(field, f"expected {what or 'one of'} {options}, got {value!r}")
    return value


def _int_list(field: str, value: object, minimum: int, what: str) -> tuple[int, ...]:
    items = list(value) if isinstance(value, (list, tuple)) else None
    if items is None or any(isinstance(v, bool) or not isinstance(v, int) or v < minimum for v in items):
        raise ConfigError(field, f"{what}, got {value!r}")
    return tuple(items)


# -- model.sdf ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MlpSdfSettings(Node):
    """``model.sdf`` for the MLP (:class:`~sdfrecon.models.sdf_net.SDFNet`; ``assignment``,
    ``geometric`` or any name but ``grid`` / ``hashgrid``): ``n_frequencies`` harmonics of the
    input, ``n_layers`` hidden layers of ``hidden`` units with ``activation`` (``softplus_beta``
    for softplus), ``init`` ``default`` or ``geometric`` (a sphere of ``init_radius`` network
    units), ``skips``: layers (1 … n_layers − 1) that take the embedding again;
    ``residual_resolution`` > 0: a grid of that many vertices per axis of signed-distance offsets
    added to the MLP (:mod:`sdfrecon.models.residual_grid`; 0: none), learning at ``lr_factor`` ×
    the task's rate. Defaults: the reference writeup's network (``conf/model/sdf/assignment.yaml``)."""

    NODE: ClassVar[str] = "model.sdf"

    name: str = "assignment"
    n_frequencies: int = 6
    hidden: int = 128
    n_layers: int = 5
    activation: str = "relu"
    softplus_beta: float = 100.0
    init: str = "default"
    init_radius: float = 0.5
    skips: tuple[int, ...] = ()
    residual_resolution: int = 0
    lr_factor: float = 1.0

    def __post_init__(self) -> None:
        p = "model.sdf."
        require_int(p + "n_frequencies", self.n_frequencies, 0)
        require_int(p + "residual_resolution", self.residual_resolution, 0)
        if self.residual_resolution == 1:
            raise ConfigError(p + "residual_resolution", "need 0 (no residual grid) or at least 2 vertices per axis, got 1")
        set_frozen(self, "lr_factor", require_number(p + "lr_factor", self.lr_factor, open_low=True))
        require_int(p + "hidden", self.hidden, 1)
        require_int(p + "n_layers", self.n_layers, 1)
        _one_of(p + "activation", self.activation, ACTIVATIONS)
        set_frozen(self, "softplus_beta", require_number(p + "softplus_beta", self.softplus_beta, open_low=True))
        _one_of(p + "init", self.init, INITS)
        set_frozen(self, "init_radius", require_number(p + "init_radius", self.init_radius, open_low=True))
        skips = _int_list(p + "skips", [] if self.skips is None else self.skips, 0, "expected a list of layer indices")
        for s in skips:
            if not 0 < s < self.n_layers:
                raise ConfigError(p + "skips", f"skip layer {s} must lie in 1..{self.n_layers - 1}")
        set_frozen(self, "skips", skips)


@dataclass(frozen=True)
class _GridSdfBase(Node):
    """What the grid SDFs share: the ReLU MLP on the features (``n_layers`` of ``hidden``), the
    starting sphere (``init_radius`` network units), the encoding's starting spread ``init_std``,
    and ``lr_factor``: the grids' learning rate is this times ``task.train.lr``."""

    NODE: ClassVar[str] = "model.sdf"

    hidden: int = 64
    n_layers: int = 2
    init_radius: float = 0.5
    init_std: float = 0.01
    lr_factor: float = 10.0

    def __post_init__(self) -> None:
        p = "model.sdf."
        require_int(p + "hidden", self.hidden, 1)
        require_int(p + "n_layers", self.n_layers, 1)
        if isinstance(self.init_radius, bool) or not isinstance(self.init_radius, (int, float)) or \
                not self.init_radius > 0:
            raise ConfigError(p + "init_radius", f"must be positive, got {self.init_radius!r}")
        set_frozen(self, "init_std", require_number(p + "init_std", self.init_std))
        set_frozen(self, "lr_factor", require_number(p + "lr_factor", self.lr_factor, open_low=True))


@dataclass(frozen=True)
class GridSdfSettings(_GridSdfBase):
    """``model.sdf`` for ``grid`` (:class:`~sdfrecon.models.grid_sdf.GridSDF`,
    ``conf/model/sdf/grid.yaml``): one dense grid of ``channels`` features per entry of
    ``resolutions`` (vertices per axis, ≥ 2), level l used from training step
    ``level_steps[l]`` (null: every level from step 0; the first level from step 0)."""

    name: str = "grid"
    resolutions: tuple[int, ...] = (32, 64, 128)
    channels: int = 4
    level_steps: tuple[int, ...] | None = (0, 0, 400)

    def __post_init__(self) -> None:
        p = "model.sdf."
        res = list(self.resolutions) if isinstance(self.resolutions, (list, tuple)) else []
        if not res or any(isinstance(r, bool) or not isinstance(r, int) or r < 2 for r in res):
            raise ConfigError(p + "resolutions", f"need one or more resolutions ≥ 2, got {self.resolutions!r}")
        set_frozen(self, "resolutions", tuple(res))
        steps = [0] * len(res) if self.level_steps is None else \
            (list(self.level_steps) if isinstance(self.level_steps, (list, tuple)) else [])
        if len(steps) != len(res) or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in steps):
            raise ConfigError(p + "level_steps", f"need one integer ≥ 0 per resolution ({len(res)}), "
                              f"got {self.level_steps!r}")
        if steps[0] != 0:
            raise ConfigError(p + "level_steps", f"the first level must be used from step 0, got {steps[0]}")
        set_frozen(self, "level_steps", tuple(steps))
        require_int(p + "channels", self.channels, 1)
        super().__post_init__()


@dataclass(frozen=True)
class HashGridSdfSettings(_GridSdfBase):
    """``model.sdf`` for ``hashgrid`` (:class:`~sdfrecon.models.hash_grid_sdf.HashGridSDF`,
    ``conf/model/sdf/hashgrid.yaml``): ``n_levels`` resolutions in geometric steps from
    ``base_resolution`` to ``max_resolution`` (vertices per axis), ``n_features_per_level``,
    tables of 2^``log2_table_size`` rows (4 … 26); tables start uniform in ±``init_std``."""

    name: str = "hashgrid"
    n_levels: int = 16
    n_features_per_level: int = 2
    log2_table_size: int = 19
    base_resolution: int = 16
    max_resolution: int = 512
    init_std: float = 1e-4

    def __post_init__(self) -> None:
        p = "model.sdf."
        for key, lo in (("n_levels", 1), ("n_features_per_level", 1), ("log2_table_size", 4),
                        ("base_resolution", 2), ("max_resolution", 2)):
            require_int(p + key, getattr(self, key), lo)
        if self.log2_table_size > 26:
            raise ConfigError(p + "log2_table_size", f"at most 26 (2^26 rows a level), got {self.log2_table_size}")
        if self.max_resolution < self.base_resolution:
            raise ConfigError(p + "max_resolution",
                              f"must be ≥ base_resolution ({self.base_resolution}), got {self.max_resolution}")
        super().__post_init__()


#: the SDF settings class of each ``model.sdf.name`` (any other name: the MLP's)
SDF_KINDS: dict[str, type] = {"grid": GridSdfSettings, "hashgrid": HashGridSdfSettings}
SdfSettings = MlpSdfSettings | GridSdfSettings | HashGridSdfSettings


def _node(where: str, cfg: Any) -> dict[str, Any]:
    cfg = to_plain(cfg)
    if not isinstance(cfg, dict):
        raise ConfigError(where, f"expected a mapping, got {cfg!r}")
    return cfg


def sdf_settings(cfg: Any) -> SdfSettings:
    """The settings of a ``model.sdf`` node (a settings object, a dict or a DictConfig): the
    class its ``name`` picks (:data:`SDF_KINDS`; any other name, or none, the MLP's)."""
    if isinstance(cfg, (MlpSdfSettings, GridSdfSettings, HashGridSdfSettings)):
        return cfg
    node = _node("model.sdf", cfg)
    cls = SDF_KINDS[node["name"]] if node.get("name") in SDF_KINDS else MlpSdfSettings
    return cls(**node_dict("model.sdf", node, cls))


# -- model.color ----------------------------------------------------------------------------------

VIEW_ENCODINGS = ("harmonic", "sh")
#: how the first layer's weights on the embedded view direction start (``model.color.view_init``)
VIEW_INITS = ("random", "zero")
SH_MAX_DEGREE = 3  # the highest degree sdfrecon.models.spherical_harmonics evaluates


@dataclass(frozen=True)
class ColorSettings(Node):
    """``model.color`` (:class:`~sdfrecon.models.color_net.ColorNet`): ``n_frequencies``
    harmonics of the point, ``n_layers`` ReLU layers of ``hidden``, ``n_features`` SDF features
    fed in (the SDF grows a head that wide; 0: none), the normal (``use_normals``) and the view
    direction embedded with ``view_frequencies`` harmonics (``use_view_dirs``), and ``plane_channels``
    features from each of three axis-aligned feature planes of ``plane_resolution``² vertices
    (0: none; a triplane, EG3D/TensoRF). ``view_encoding``: ``harmonic`` (the embedded direction is an
    input of the MLP) or ``sh`` (the MLP writes per-point coefficients of real spherical harmonics of
    the direction up to ``sh_degree``, a low-order view dependence). ``view_init`` (harmonic): the
    first layer's weights on the embedded direction start ``random`` (PyTorch's default) or at
    ``zero``, so the colour starts view-independent and a ``task.train.view_ramp`` lets in no random
    view signal (measured on the hex nut, 2026-12-24: no better; README). Defaults: the reference
    writeup's network (``conf/model/color/assignment.yaml``)."""

    NODE: ClassVar[str] = "model.color"

    name: str = "assignment"
    n_frequencies: int = 6
    hidden: int = 128
    n_layers: int = 5
    n_features: int = 0
    use_normals: bool = False
    use_view_dirs: bool = False
    view_frequencies: int = 4
    plane_resolution: int = 0
    plane_channels: int = 4
    plane_init_std: float = 0.01
    view_encoding: str = "harmonic"
    sh_degree: int = 2
    view_init: str = "random"

    def __post_init__(self) -> None:
        p = "model.color."
        _one_of(p + "view_encoding", self.view_encoding, VIEW_ENCODINGS)
        _one_of(p + "view_init", self.view_init, VIEW_INITS)
        require_int(p + "sh_degree", self.sh_degree, 1)
        if self.sh_degree > SH_MAX_DEGREE:
            raise ConfigError(p + "sh_degree", f"must be at most {SH_MAX_DEGREE}, got {self.sh_degree}")
        for key, lo in (("n_frequencies", 0), ("hidden", 1), ("n_layers", 1), ("n_features", 0),
                        ("view_frequencies", 0), ("plane_resolution", 0), ("plane_channels", 1)):
            require_int(p + key, getattr(self, key), lo)
        if self.plane_resolution == 1:
            raise ConfigError(p + "plane_resolution", "must be 0 (no planes) or at least 2 vertices a side, got 1")
        set_frozen(self, "plane_init_std", require_number(p + "plane_init_std", self.plane_init_std, 0.0, 1.0))
        require_flags(self, p)


# -- model.density --------------------------------------------------------------------------------

def _positive(field: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < float(value) < math.inf:
        raise ConfigError(field, f"must be a positive finite number, got {value!r}")
    return float(value)


def _sharpness(field: str, value: object) -> float:
    s = _positive(field, value)
    if not 1e-6 <= s <= 1e8:
        raise ConfigError(field, f"must lie in [1e-6, 1e8], got {s}")
    return s


@dataclass(frozen=True)
class VolSDFSettings(Node):
    """``model.density`` for ``volsdf`` (:class:`~sdfrecon.models.density.VolSDFDensity`):
    ``beta`` (world units; the start when ``learn_beta``, then kept above ``beta_min``),
    ``alpha`` (null: 1/β, VolSDF's choice; a number: fixed, or learnt when ``learn_alpha``)."""

    NODE: ClassVar[str] = "model.density"

    name: str = "volsdf"
    beta: float = 0.05
    alpha: float | None = None
    learn_beta: bool = True
    learn_alpha: bool = False
    beta_min: float = 1e-4

    def __post_init__(self) -> None:
        p = "model.density."
        set_frozen(self, "beta", _positive(p + "beta", self.beta))
        bm = self.beta_min
        if isinstance(bm, bool) or not isinstance(bm, (int, float)) or not 0 <= bm < math.inf:
            raise ConfigError(p + "beta_min", f"must be a non-negative number, got {bm!r}")
        set_frozen(self, "beta_min", float(bm))
        require_flags(self, p)
        if self.alpha is None and self.learn_alpha:
            raise ConfigError(p + "learn_alpha", "alpha is tied to 1/beta (alpha: null); "
                              "give a number for alpha to learn it")
        if self.learn_beta and not self.beta > self.beta_min:
            raise ConfigError(p + "beta", f"a learnable beta must exceed beta_min ({self.beta_min}), got {self.beta}")
        if not self.learn_beta and self.beta < self.beta_min:
            raise ConfigError(p + "beta", f"must be at least beta_min ({self.beta_min}), got {self.beta}")
        if self.alpha is not None:
            set_frozen(self, "alpha", _positive(p + "alpha", self.alpha))


@dataclass(frozen=True)
class NeuSNaiveSettings(Node):
    """``model.density`` for ``neus_naive`` (:class:`~sdfrecon.models.density.NeuSNaiveDensity`):
    the sharpness ``s`` (inverse world units, in [1e-6, 1e8]; the start when ``learn_s``)."""

    NODE: ClassVar[str] = "model.density"

    name: str = "neus_naive"
    s: float = 50.0
    learn_s: bool = True

    def __post_init__(self) -> None:
        set_frozen(self, "s", _sharpness("model.density.s", self.s))
        require_flags(self, "model.density.")


@dataclass(frozen=True)
class NeuSSettings(NeuSNaiveSettings):
    """``model.density`` for ``neus`` (:class:`~sdfrecon.models.density.NeuSDensity`): ``s`` as
    for the naive density, and ``max_slope``, the clamp of |dSDF/dt| estimated along a ray."""

    name: str = "neus"
    s: float = 20.0
    max_slope: float = 1000.0

    def __post_init__(self) -> None:
        super().__post_init__()
        set_frozen(self, "max_slope", _positive("model.density.max_slope", self.max_slope))


#: the density settings class of each ``model.density.name``
DENSITY_KINDS: dict[str, type] = {"volsdf": VolSDFSettings, "neus_naive": NeuSNaiveSettings, "neus": NeuSSettings}
#: a ``model.density`` node without a name is VolSDF's
DEFAULT_DENSITY = "volsdf"
DensitySettings = VolSDFSettings | NeuSNaiveSettings | NeuSSettings


def density_settings(cfg: Any) -> DensitySettings:
    """The settings of a ``model.density`` node (a settings object, a dict or a DictConfig), by
    its ``name`` (:data:`DENSITY_KINDS`; none: :data:`DEFAULT_DENSITY`)."""
    if isinstance(cfg, (VolSDFSettings, NeuSNaiveSettings)):
        return cfg
    node = _node("model.density", cfg)
    name = node["name"] if "name" in node else DEFAULT_DENSITY
    if name not in DENSITY_KINDS:
        raise ConfigError("model.density.name", f"unknown density {name!r}; expected one of {sorted(DENSITY_KINDS)}")
    cls = DENSITY_KINDS[name]
    return cls(**node_dict("model.density", node, cls))


# -- model.background -----------------------------------------------------------------------------

@dataclass(frozen=True)
class BackgroundSettings(Node):
    """``model.background`` (beyond the bounding sphere, :mod:`sdfrecon.models.background`):
    ``kind`` ``constant`` (the dataset's background colour), ``directional`` (a small MLP of the
    ray's direction with ``n_frequencies`` harmonics and ``n_layers`` ReLU layers of ``hidden``:
    an environment at infinity) or ``auto`` (directional exactly when the dataset has no masks)."""

    NODE: ClassVar[str] = "model.background"

    kind: str = "auto"
    n_frequencies: int = 4
    hidden: int = 32
    n_layers: int = 2

    def __post_init__(self) -> None:
        p = "model.background."
        _one_of(p + "kind", self.kind, BACKGROUND_KINDS)
        for key, lo in (("n_frequencies", 0), ("hidden", 1), ("n_layers", 0)):
            require_int(p + key, getattr(self, key), lo)

    def kind_for(self, has_masks: bool) -> str:
        """The background a dataset gets: ``kind``, with ``auto`` → ``directional`` exactly when
        the dataset has no masks."""
        if self.kind == "auto":
            return "constant" if has_masks else "directional"
        return self.kind

    @classmethod
    def from_config(cls, cfg: Any) -> "BackgroundSettings":
        """From a ``model.background`` node (null or missing: every default)."""
        return cfg if isinstance(cfg, cls) else cls(**node_dict(cls.NODE, {} if cfg is None else cfg, cls))
