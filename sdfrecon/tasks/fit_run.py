"""The run of a fitting task, one skeleton for ``task=fit_points`` and ``task=fit_images``.

:meth:`FitRun.run` is the whole run: read and check the ``task`` node (before any work), seed,
build the fitter, describe it in the summary, start (pre-train) or resume from the checkpoint,
train with evaluations at the configured steps and seconds, then the task's final part
(:meth:`FitRun.finish`: final evaluation, the mesh, pictures, summary), and last shrink the
checkpoint to what ``task.train.keep_checkpoint`` keeps. A task subclasses it and fills in what
differs: its settings class, how it builds its fitter, what it evaluates, how it finishes. The
shared parts of finishing (the final metrics row, the mesh in the input's world with its
per-vertex error, the summary's closing values, a mesh turntable) are methods here.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, Callable, ClassVar

import numpy as np
import torch
from omegaconf import DictConfig

from sdfrecon.config.device import resolve_device
from sdfrecon.evaluation.mesh_error import GroundTruth, write_mesh_error
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.records.runs import RunRecord
from sdfrecon.training.checkpoint import CHECKPOINT_NAME, keep_checkpoint
from sdfrecon.training.loop import seed_everything, start_training, train_loop


class FitRun(ABC):
    """One run of a fitting task in ``record`` (its directory holds every output).

    Attributes for subclasses: ``cfg`` (the composed config), ``settings`` (the task node, a
    ``SETTINGS`` object), ``device``, ``fitter``, ``out_dir``, ``checkpoint_path``."""

    #: the settings class of the task node (``from_config`` checks every value)
    SETTINGS: ClassVar[type]

    def __init__(self, cfg: DictConfig, record: RunRecord):
        self.cfg, self.record = cfg, record
        self.settings = self.SETTINGS.from_config(cfg.task)  # every value checked before any work
        self.device = resolve_device(cfg.device)
        seed_everything(int(cfg.seed))
        self.fitter = self.build_fitter()
        self.out_dir = Path(record.dir)
        self.checkpoint_path = self.out_dir / CHECKPOINT_NAME

    # -- what a task fills in ---------------------------------------------------------------------
    @abstractmethod
    def build_fitter(self) -> Any:
        """Load the data and build the fitter (``step()``, ``step_count``, ``train_seconds``,
        ``guard``, checkpoints)."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """What the summary says of the data and the model before training."""

    @abstractmethod
    def subject(self) -> str:
        """The name on the progress bar (the dataset's)."""

    @abstractmethod
    def evaluate(self, tag: str) -> dict[str, Any]:
        """One evaluation during training (``tag``: its step or seconds mark): its metrics row."""

    @abstractmethod
    def finish(self) -> None:
        """The final evaluation, the mesh, pictures and summary (raise to fail the run)."""

    #: the progress bar's postfix from the last losses (None: the losses themselves)
    postfix: Callable[[dict[str, float]], dict[str, str]] | None = None

    # -- the run ------------------------------------------------------------------------------------
    def run(self) -> None:
        """Start or resume, train with evaluations, finish, keep what a completed run keeps."""
        t, ev = self.settings.train, self.settings.eval
        self.record.update_summary(device=str(self.device), **self.describe())
        start_training(self.fitter, self.record, self.checkpoint_path, resume=bool(self.cfg.resume))
        train_loop(self.fitter, self.record, steps=t.stop_steps, max_seconds=t.max_seconds,
                   eval_every=ev.every_steps, eval_marks=list(ev.at_seconds), checkpoint_every=t.checkpoint_every,
                   checkpoint_path=self.checkpoint_path, log_eval=self.log_eval, device=self.device,
                   desc=f"fit {self.subject()}", progress=bool(self.cfg.progress), postfix=self.postfix)
        self.finish()
        # completed: the checkpoint shrinks to what task.train.keep_checkpoint keeps
        keep_checkpoint(self.fitter, self.record, self.checkpoint_path, t.keep_checkpoint)

    def log_eval(self, tag: str) -> None:
        """Log one evaluation row (``at``: the step or seconds mark ``tag``)."""
        self.log_row(tag, self.evaluate(tag))

    # -- shared parts of finishing ----------------------------------------------------------------
    def log_row(self, tag: str, metrics: dict[str, Any]) -> None:
        """An evaluation row of ``metrics.jsonl`` at the fitter's step and training time."""
        self.record.log_metrics(step=self.fitter.step_count, kind="eval", at=tag,
                                train_seconds=self.fitter.train_seconds, **metrics)

    def save_mesh(self, mesh: Mesh, truth: GroundTruth | None, diagonal: float | None,
                  world_from_scene: Any = None) -> None:
        """Write ``mesh.ply`` in the input's world coordinates (``world_from_scene``: a similarity
        undoing a loader's normalisation; None: the mesh's own) and, with a ground truth, the
        per-vertex error and the truth beside it for the viewer."""
        out = mesh if world_from_scene is None else mesh.similarity(world_from_scene)
        self.record.add_artifact(out.save_ply(self.out_dir / "mesh.ply"), "mesh")
        if world_from_scene is not None:
            self.record.update_summary(world_from_scene=np.asarray(world_from_scene).tolist())
        if truth is not None and diagonal is not None:
            write_mesh_error(self.record, mesh, truth, float(diagonal), "mesh.ply", world_from_scene)

    def close_summary(self, **values: Any) -> None:
        """The summary's closing values: steps, training time, skipped (NaN) steps, ``values``."""
        self.record.update_summary(steps=self.fitter.step_count, train_seconds=self.fitter.train_seconds,
                                   nan_steps=self.fitter.guard.count, **values)

    def save_turntable(self, name: str, frames: list[np.ndarray]) -> None:
        """Write ``name`` (a GIF of ``frames`` at ``task.gif.fps``)."""
        from sdfrecon.render.viz import save_gif

        self.record.add_artifact(save_gif(self.out_dir / name, frames, fps=self.settings.gif.fps), "gif")

    def mesh_turntable(self, name: str, mesh: Mesh | None = None, points: torch.Tensor | np.ndarray | None = None,
                       up: Any = (0.0, 0.0, 1.0)) -> None:
        """A turntable of ``mesh`` (or of ``points``) about ``up``, at ``task.gif`` frames and size."""
        from sdfrecon.render.viz import turntable_frames

        gif = self.settings.gif
        self.save_turntable(name, turntable_frames(mesh=mesh, points=points, n_frames=gif.frames, size=gif.size,
                                                   up=tuple(float(u) for u in up)))
