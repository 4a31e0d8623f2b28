"""Construction tasks: targets to reach and obstacles to avoid (paper §3.1–3.2), loaded from YAML.

One YAML file per task, with exactly these keys::

    name: t06_counterweight
    targets: [[3.5, 2.0]]              # points (x, z), block units
    obstacles:                          # axis-aligned squares
      - {x: 3.5, z: 0.5, size: 1.0}     # centre (x, z) and side length
    shapes: [square, trapezoid]         # optional, default both
    max_blocks: 10                      # optional, default 10

``obstacles`` may be omitted for a task without any. Loading validates every field and
raises :class:`TaskError` naming the file and the field that is wrong.

The benchmark's known solutions (``conf/tasks/benchmark/known_solutions.json``, written by
``python -m bbrl.search --write``) are read and stored here too: one plan per task, never
replaced by a worse one (:func:`merge_solutions`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from bbrl import geometry as geo

#: The benchmark's task files (``t01_*.yaml`` … ``t15_*.yaml``).
BENCHMARK_DIR = Path(__file__).resolve().parent.parent / "conf" / "tasks" / "benchmark"
#: The benchmark's known solutions: one plan (and its search statistics) per task.
KNOWN_SOLUTIONS = BENCHMARK_DIR / "known_solutions.json"
DEFAULT_MAX_BLOCKS = 10
_KEYS = {"name", "targets", "obstacles", "shapes", "max_blocks"}
_OBSTACLE_KEYS = {"x", "z", "size"}


class TaskError(ValueError):
    """A task definition that is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class Obstacle:
    """An axis-aligned square region that no block may touch: centre ``(x, z)`` and side ``size``."""

    x: float
    z: float
    size: float

    @property
    def polygon(self) -> geo.Array:
        return geo.box_polygon(self.x, self.z, self.size)


@dataclass(frozen=True)
class Task:
    """A construction task: targets (points) to reach, obstacles to avoid, allowed shapes, block budget."""

    name: str
    targets: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...] = ()
    shapes: tuple[str, ...] = geo.SHAPE_NAMES
    max_blocks: int = DEFAULT_MAX_BLOCKS
    source: str = field(default="", compare=False)

    @property
    def target_array(self) -> geo.Array:
        return np.asarray(self.targets, dtype=np.float64).reshape(-1, 2)

    @property
    def obstacle_polygons(self) -> geo.Array:
        if not self.obstacles:
            return np.zeros((0, 4, 2))
        return np.stack([o.polygon for o in self.obstacles])

    def as_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "targets": [list(t) for t in self.targets],
            "obstacles": [{"x": o.x, "z": o.z, "size": o.size} for o in self.obstacles],
            "shapes": list(self.shapes),
            "max_blocks": self.max_blocks,
        }

    @staticmethod
    def from_dict(data: object, source: str = "<dict>") -> Task:
        """Build and validate a task from parsed YAML; errors name ``source`` and the field."""
        return _parse(data, source)


def _fail(source: str, fld: str, msg: str) -> TaskError:
    return TaskError(f"{source}: field '{fld}': {msg}")


def _number(value: object, source: str, fld: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, fld, f"expected a number, got {type(value).__name__} {value!r}")
    if not math.isfinite(value):
        raise _fail(source, fld, f"expected a finite number, got {value!r}")
    return float(value)


def _in_space(x: float, z: float) -> bool:
    return geo.X_MIN <= x <= geo.X_MAX and geo.Z_MIN <= z <= geo.Z_MAX


def _parse(data: object, source: str) -> Task:
    if not isinstance(data, dict):
        raise TaskError(f"{source}: expected a mapping with keys {sorted(_KEYS)}, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - _KEYS)
    if unknown:
        raise TaskError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise _fail(source, "name", f"expected a non-empty string, got {name!r}")
    targets = _parse_targets(data.get("targets"), source)
    obstacles = _parse_obstacles(data.get("obstacles", []), source)
    for i, (tx, tz) in enumerate(targets):
        for j, o in enumerate(obstacles):
            if abs(tx - o.x) <= o.size / 2 + geo.EXACT_TOL and abs(tz - o.z) <= o.size / 2 + geo.EXACT_TOL:
                raise _fail(source, f"targets[{i}]", f"target ({tx:g}, {tz:g}) lies inside obstacles[{j}]")
    shapes = data.get("shapes", list(geo.SHAPE_NAMES))
    if not isinstance(shapes, list) or not shapes:
        raise _fail(source, "shapes", f"expected a non-empty list of {list(geo.SHAPE_NAMES)}, got {shapes!r}")
    for i, s in enumerate(shapes):
        if s not in geo.SHAPES:
            raise _fail(source, f"shapes[{i}]", f"unknown shape {s!r}; known: {list(geo.SHAPE_NAMES)}")
    if len(set(shapes)) != len(shapes):
        raise _fail(source, "shapes", f"duplicate shapes in {shapes}")
    max_blocks = data.get("max_blocks", DEFAULT_MAX_BLOCKS)
    if isinstance(max_blocks, bool) or not isinstance(max_blocks, int) or max_blocks <= 0:
        raise _fail(source, "max_blocks", f"expected a positive integer, got {max_blocks!r}")
    # Keep the configured order of shapes canonical (the action set's order depends on it).
    ordered = tuple(s for s in geo.SHAPE_NAMES if s in shapes)
    return Task(name.strip(), targets, obstacles, ordered, max_blocks, source)


def _parse_targets(value: object, source: str) -> tuple[tuple[float, float], ...]:
    if value is None:
        raise _fail(source, "targets", "missing: a task needs at least one target [x, z]")
    if not isinstance(value, list) or not value:
        raise _fail(source, "targets", f"expected a non-empty list of [x, z] points, got {value!r}")
    out = []
    for i, t in enumerate(value):
        if not isinstance(t, list) or len(t) != 2:
            raise _fail(source, f"targets[{i}]", f"expected a point [x, z], got {t!r}")
        x, z = _number(t[0], source, f"targets[{i}][0]"), _number(t[1], source, f"targets[{i}][1]")
        if not _in_space(x, z):
            raise _fail(source, f"targets[{i}]", f"target ({x:g}, {z:g}) lies outside the construction space")
        out.append((x, z))
    return tuple(out)


def _parse_obstacles(value: object, source: str) -> tuple[Obstacle, ...]:
    if value is None:
        return ()
    if not isinstance(value, list):
        raise _fail(source, "obstacles", f"expected a list of {{x, z, size}} mappings, got {value!r}")
    out = []
    for i, o in enumerate(value):
        fld = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise _fail(source, fld, f"expected a mapping {{x, z, size}}, got {o!r}")
        keys = set(map(str, o))
        if keys != _OBSTACLE_KEYS:
            missing, extra = sorted(_OBSTACLE_KEYS - keys), sorted(keys - _OBSTACLE_KEYS)
            raise _fail(source, fld, f"expected keys x, z, size (missing {missing}, unknown {extra})")
        x = _number(o["x"], source, f"{fld}.x")
        z = _number(o["z"], source, f"{fld}.z")
        size = _number(o["size"], source, f"{fld}.size")
        if size <= 0:
            raise _fail(source, f"{fld}.size", f"must be positive, got {size:g}")
        h = size / 2
        if not (_in_space(x - h, z - h) and _in_space(x + h, z + h)):
            raise _fail(source, fld, f"obstacle centred at ({x:g}, {z:g}) with size {size:g} leaves the space")
        out.append(Obstacle(x, z, size))
    return tuple(out)


def load_task(path: str | Path) -> Task:
    """Load and validate one task YAML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise TaskError(f"{p}: cannot read task file: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TaskError(f"{p}: invalid YAML: {exc}") from None
    return _parse(data, str(p))


def load_tasks(paths: list[str | Path]) -> list[Task]:
    """Load several task files; names must be unique."""
    tasks = [load_task(p) for p in paths]
    seen: dict[str, str] = {}
    for t in tasks:
        if t.name in seen:
            raise TaskError(f"{t.source}: field 'name': {t.name!r} is also the name of {seen[t.name]}")
        seen[t.name] = t.source
    return tasks


def benchmark_files() -> list[Path]:
    """The 15 benchmark task files, in order."""
    return sorted(BENCHMARK_DIR.glob("t[0-9][0-9]_*.yaml"))


def benchmark() -> list[Task]:
    """The 15 benchmark tasks, in order (``t01`` … ``t15``)."""
    return load_tasks(list(benchmark_files()))


def benchmark_tasks(names: list[str] | tuple[str, ...] | None = None) -> list[Task]:
    """The benchmark tasks selected by name (``t06_counterweight``) or number prefix (``t06``), in the given order.

    Args:
        names: The tasks to select; ``None`` or empty selects all 15 in order.

    Returns:
        The selected tasks.

    Raises:
        TaskError: Some names match no benchmark task (the message lists them and the known names).
    """
    tasks = benchmark()
    if not names:
        return tasks
    by_key = {t.name: t for t in tasks} | {t.name.split("_", 1)[0]: t for t in tasks}
    unknown = [n for n in names if n not in by_key]
    if unknown:
        raise TaskError(f"unknown benchmark task(s) {unknown}; known: {[t.name for t in tasks]}")
    return [by_key[n] for n in names]


def task_by_name(name: str) -> Task:
    """A benchmark task by its name (``t06_counterweight``) or number prefix (``t06``); see :func:`benchmark_tasks`."""
    return benchmark_tasks([name])[0]


def load_known_solutions(path: str | Path = KNOWN_SOLUTIONS) -> dict[str, list[geo.Block]]:
    """The benchmark's stored solutions: task name → placed blocks in order."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    return {
        name: [geo.Block(p["shape"], geo.Pose(p["x"], p["z"], p["theta"])) for p in entry["placements"]]
        for name, entry in data["solutions"].items()
    }


def _better(new: dict, old: dict) -> bool:
    """A solved plan beats an unsolved one; then fewer blocks; then a larger margin."""
    if new["solved"] != old["solved"]:
        return bool(new["solved"])
    if new["n_blocks"] != old["n_blocks"]:
        return new["n_blocks"] < old["n_blocks"]
    return new["margin"] > old["margin"]


def merge_solutions(old: dict[str, dict], new: dict[str, dict]) -> tuple[dict[str, dict], list[str]]:
    """Stored solutions updated with a search's results, never made worse.

    Beam search is a heuristic (a failed or longer plan from a new search says nothing about the
    stored one, which replays as a valid solution), so an entry is replaced only by a better plan.
    Returns the merged solutions, sorted by task, and the tasks whose stored entry was kept.
    """
    merged, kept = dict(old), []
    for name, result in new.items():
        if name in merged and not _better(result, merged[name]):
            kept.append(name)
        else:
            merged[name] = result
    return dict(sorted(merged.items())), kept


def store_known_solutions(
    results: dict[str, dict],
    generated_by: str,
    physics: str,
    *,
    replace: bool = False,
    path: str | Path = KNOWN_SOLUTIONS,
) -> list[str]:
    """Write search results (``SearchResult.as_dict()`` by task) into the known-solutions file.

    Args:
        results: The new entries, by task name.
        generated_by: The command that produced them (stored in the file).
        physics: The name of the physics preset they were planned with (stored in the file).
        replace: Replace every stored entry named in ``results`` (after a change of the physics
            default) instead of keeping the better plan (:func:`merge_solutions`).
        path: The file; created if absent.

    Returns:
        The tasks whose stored entry was kept because the new plan is not better.
    """
    path = Path(path)
    data = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {"solutions": {}}
    if replace:
        data["solutions"], kept = dict(sorted({**data["solutions"], **results}.items())), []
    else:
        data["solutions"], kept = merge_solutions(data["solutions"], results)
    data["generated_by"] = generated_by
    data["physics"] = physics
    path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return kept
