"""The ``task`` node of ``task=render`` (``conf/task/render.yaml``) as one frozen object."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from sdfrecon.config.errors import ConfigError, require_flags, set_frozen
from sdfrecon.config.settings_base import Node, require_number


@dataclass(frozen=True)
class RenderTaskSettings(Node):
    """``task=render``: ``subject`` names the run directory (the YAML's ``${scene.name}``);
    ``save_views`` writes ``views/rgb_NNN.png`` (and ``depth_NNN.png`` with ``save_depth``);
    ``gif`` a turntable over all views at ``fps`` frames a second."""

    NODE: ClassVar[str] = "task"

    name: str = "render"
    subject: str | None = None
    save_views: bool = True
    save_depth: bool = True
    gif: bool = True
    fps: float = 12.0

    def __post_init__(self) -> None:
        if self.name != "render":
            raise ConfigError("task.name", f"expected render, got {self.name!r}")
        require_flags(self, "task.")
        set_frozen(self, "fps", require_number("task.fps", self.fps, open_low=True))
