"""Exact variants of tasks, for measuring generalisation: mirrored in x, shifted along x.

``mirror``: every target, obstacle and block at ``x`` goes to ``-x`` (a block's angle to
``-θ``: both shapes are symmetric about their vertical axis). ``shift+1`` / ``shift-1``:
everything moves by ±1 block along x. Both are symmetries of the physics (gravity is
vertical, the floor is flat, the placement lattice — floor grid and face offsets — is
symmetric and has a 0.5 step), so a task's stored solution, transformed the same way, is a
solution of the variant; :func:`solution_is_feasible` checks that on the run's action set.
A shifted task whose targets, obstacles or solution would leave the construction space is
not a variant (it is dropped and named in the log).

Used through the task config: ``tasks.transform=mirror`` (or ``shift+1``, ``shift-1``;
default ``none``) with any ``tasks=...`` selection, e.g. ``python -m bbrl.evaluate
policy=checkpoint checkpoint=PATH tasks=all tasks.transform=mirror``. Pure geometry (no torch).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bbrl import geometry as geo
from bbrl.assembly import Assembly, Physics
from bbrl.geometry import Block, Pose
from bbrl.tasks import Task, TaskError

TRANSFORMS = ("none", "mirror", "shift+1", "shift-1")


def _shift(transform: str) -> float:
    return {"shift+1": 1.0, "shift-1": -1.0}[transform]


def transform_block(block: Block, transform: str) -> Block:
    """``block`` under ``transform`` (one of :data:`TRANSFORMS`)."""
    p = block.pose
    if transform == "none":
        return block
    if transform == "mirror":
        return Block(block.shape, Pose(-p.x if p.x != 0 else 0.0, p.z, (-p.theta) % 360.0))
    return Block(block.shape, Pose(p.x + _shift(transform), p.z, p.theta))


def transform_task(task: Task, transform: str) -> Task:
    """``task`` under ``transform``, validated like a task file (raises :class:`TaskError` if it leaves the space)."""
    if transform not in TRANSFORMS:
        raise TaskError(f"tasks.transform: expected one of {list(TRANSFORMS)}, got {transform!r}")
    if transform == "none":
        return task

    def fx(x: float) -> float:
        return -x if transform == "mirror" else x + _shift(transform)

    data = task.as_dict()
    data["name"] = f"{task.name}~{transform}"
    data["targets"] = [[fx(x), z] for x, z in task.targets]
    data["obstacles"] = [{"x": fx(o.x), "z": o.z, "size": o.size} for o in task.obstacles]
    for i, o in enumerate(data["obstacles"]):
        half = o["size"] / 2
        if o["x"] - half < geo.X_MIN or o["x"] + half > geo.X_MAX:
            raise TaskError(f"{task.name}~{transform}: field 'obstacles[{i}]': leaves the construction space")
    return Task.from_dict(data, source=f"{task.source or task.name} ({transform})")


def solution_is_feasible(task: Task, blocks: Sequence[Block], physics: Physics) -> bool:
    """Whether ``blocks`` is, step by step, a sequence of feasible placements that reaches every target."""
    a = Assembly(task)
    for b in blocks:
        cands = a.feasible(physics).candidates
        if len(cands) == 0:
            return False
        same = (cands.shape == geo.SHAPE_NAMES.index(b.shape)) & np.all(
            np.abs(cands.pose[:, :2] - [b.pose.x, b.pose.z]) < 1e-6, axis=1
        )
        if not same.any():
            return False
        a = a.add(cands.placement(int(np.flatnonzero(same)[0])).block)
    return a.solved()


def variants(tasks: Sequence[Task], transform: str,
             solutions: dict[str, list[Block]] | None = None) -> tuple[list[Task], list[str]]:  # fmt: skip
    """The tasks that have a ``transform`` variant, transformed; and why the others do not.

    With ``solutions`` (task name → blocks), a task whose transformed solution would leave the
    construction space is dropped as well: its variant is not known to be solvable.
    """
    out, dropped = [], []
    for t in tasks:
        try:
            v = transform_task(t, transform)
        except TaskError as exc:
            dropped.append(f"{t.name}: {exc}")
            continue
        sol = (solutions or {}).get(t.name)
        if sol and transform != "none":
            polys = np.stack([transform_block(b, transform).polygon for b in sol])
            if not geo.inside_space(polys).all():
                dropped.append(f"{t.name}: its solution, {transform}, leaves the construction space")
                continue
        out.append(v)
    return out, dropped
