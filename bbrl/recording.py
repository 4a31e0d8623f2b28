"""Rerun recordings: one ``.rrd`` file per episode, timeline ``step`` (the only module that imports rerun).

Entities (open a file with ``rerun FILE.rrd``):

* ``scene/blocks`` (polygons coloured by shape), ``scene/targets``, ``scene/obstacles``,
  ``scene/chosen`` (the block placed at this step) — drawn in the images' pixel frame
  scaled by ``SCALE`` (``(x, z) → ((x + 5) · 64, (10 - z) · 64)``), so that up is up in
  Rerun's y-down 2D view and the scene lines up with the feature images;
* ``images/state`` ψ(S), ``images/action`` φ(A), ``images/obstacles``, ``images/reward`` ρ(T)
  (the paper's episode figure, columns 1–4), ``images/successor`` Ψ of the chosen action
  (column 5; its occupancy channel) and ``images/successor_reach`` (its reach channel: where
  the blocks that reach targets are expected) when a learned policy provides it;
* ``plots/reward``, ``plots/return``, ``plots/q_values`` (a bar chart over the feasible
  candidates), ``plots/chosen_q``;
* ``camera/image`` (the robot backend's frame, with the detections drawn on it by the
  backend) and ``camera/detected`` (the observed blocks, in the scene frame above) when the
  backend reports them;
* ``log`` — the outcome and any per-step messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from bbrl import geometry as geo
from bbrl.geometry import Block
from bbrl.tasks import Task

SCALE = 64.0  # scene pixels per block unit
SHAPE_RGB = {"square": (76, 114, 176), "trapezoid": (221, 132, 82)}


def _to_scene(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, np.float64)
    return np.stack([(p[..., 0] - geo.X_MIN) * SCALE, (geo.Z_MAX - p[..., 1]) * SCALE], -1)


def _closed(poly: np.ndarray) -> np.ndarray:
    return np.vstack([poly, poly[:1]])


def heatmap(img: np.ndarray, symmetric: bool = False) -> np.ndarray:
    """An RGB uint8 picture of a float image (diverging blue-white-red when ``symmetric``)."""
    a = np.asarray(img, np.float32)
    if symmetric:
        m = float(np.abs(a).max()) or 1.0
        t = np.clip(a / m, -1.0, 1.0)
        r = np.where(t > 0, 1.0, 1.0 + t)
        b = np.where(t < 0, 1.0, 1.0 - t)
        g = 1.0 - np.abs(t)
        return (np.stack([r, g, b], -1) * 255).astype(np.uint8)
    lo, hi = float(a.min()), float(a.max())
    t = (a - lo) / ((hi - lo) or 1.0)
    return (t * 255).astype(np.uint8)


class EpisodeRecorder:
    """Writes one episode to ``path`` (``.rrd``); use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path, task: Task, episode_id: str, application: str = "bbrl") -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.task = task
        self._rec = rr.RecordingStream(application, recording_id=episode_id)
        self._rec.save(str(self.path))
        self._return = 0.0
        self._log_static()

    def _log_static(self) -> None:
        rec, task = self._rec, self.task
        space = np.array(
            [[geo.X_MIN, geo.Z_MIN], [geo.X_MAX, geo.Z_MIN], [geo.X_MAX, geo.Z_MAX], [geo.X_MIN, geo.Z_MAX]]
        )
        rec.log("scene/space", rr.LineStrips2D([_to_scene(_closed(space))], colors=[[120, 120, 120]]), static=True)
        rec.log("scene/targets", rr.Points2D(_to_scene(task.target_array), colors=[[196, 78, 82]], radii=6.0),
                static=True)  # fmt: skip
        if task.obstacles:
            strips = [_to_scene(_closed(p)) for p in task.obstacle_polygons]
            rec.log("scene/obstacles", rr.LineStrips2D(strips, colors=[[85, 85, 85]], radii=2.0), static=True)
        text = f"task {task.name}: {len(task.targets)} target(s), {len(task.obstacles)} obstacle(s)"
        rec.log("log", rr.TextLog(text), static=True)

    def log_step(
        self,
        step: int,
        blocks: Sequence[Block],
        state: np.ndarray,
        action: np.ndarray,
        task_image: np.ndarray,
        reward_field: np.ndarray,
        reward: float,
        chosen: Block | None = None,
        successor: np.ndarray | None = None,
        q_values: np.ndarray | None = None,
        camera: np.ndarray | None = None,
        detected: Sequence[Block] | None = None,
        message: str | None = None,
    ) -> None:
        """Log one step: the assembly after it, the features of the decision, and the reward."""
        rec = self._rec
        rec.set_time("step", sequence=step)
        if blocks:
            strips = [_to_scene(_closed(b.polygon)) for b in blocks]
            colours = [SHAPE_RGB[b.shape] for b in blocks]
            rec.log("scene/blocks", rr.LineStrips2D(strips, colors=colours, radii=2.0))
        if chosen is not None:
            rec.log("scene/chosen", rr.LineStrips2D([_to_scene(_closed(chosen.polygon))], colors=[[40, 160, 40]],
                                                    radii=3.0))  # fmt: skip
        rec.log("images/state", rr.Image(heatmap(state)))
        rec.log("images/action", rr.Image(heatmap(action)))
        rec.log("images/obstacles", rr.Image(heatmap(task_image[0])))
        rec.log("images/reward", rr.Image(heatmap(reward_field[0] if reward_field.ndim == 3 else reward_field,
                                                  symmetric=True)))  # fmt: skip
        if successor is not None:
            rec.log("images/successor", rr.Image(heatmap(successor[0] if successor.ndim == 3 else successor)))
            if successor.ndim == 3:
                rec.log("images/successor_reach", rr.Image(heatmap(successor[1])))
        self._return += float(reward)
        rec.log("plots/reward", rr.Scalars(float(reward)))
        rec.log("plots/return", rr.Scalars(self._return))
        if q_values is not None and len(q_values):
            rec.log("plots/q_values", rr.BarChart(np.asarray(q_values, np.float64)))
            rec.log("plots/chosen_q", rr.Scalars(float(np.max(q_values))))
        if camera is not None:
            # OpenCV frames are BGR (colour) or single-channel.
            image = (
                rr.Image(camera, color_model="BGR") if camera.ndim == 3 and camera.shape[2] == 3 else rr.Image(camera)
            )
            rec.log("camera/image", image)
        if detected is not None:
            strips = [_to_scene(_closed(b.polygon)) for b in detected]
            rec.log("camera/detected", rr.LineStrips2D(strips, colors=[[240, 200, 40]], radii=2.0))
        if message:
            rec.log("log", rr.TextLog(message))

    def log_outcome(self, step: int, outcome: str, solved: bool, n_blocks: int) -> None:
        self._rec.set_time("step", sequence=step)
        level = rr.TextLogLevel.INFO if solved else rr.TextLogLevel.WARN
        text = f"outcome: {outcome}; solved: {solved}; blocks: {n_blocks}; return: {self._return:.3f}"
        self._rec.log("log", rr.TextLog(text, level=level))

    def close(self) -> None:
        self._rec.flush()
        self._rec.disconnect()

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def entity_rows(path: str | Path) -> dict[str, int]:
    """Entity path → number of logged rows in a recording (for tests and inspection)."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).store().stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows
