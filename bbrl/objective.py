"""The objective check: under the reward we train on, is solving the task the best thing to do?

A learner that maximises the discounted return ``Σ_k γ^k r_k`` solves a task only if the
best solving trajectory earns more than every failing one (running out of blocks, or a
dead end with no feasible placement left). This module searches for both, with a beam
search that maximises the discounted return itself (not a planner's heuristic):

* ``best_solve``: the best return of a trajectory that reaches every target, the larger of
  what the search found and the stored benchmark solution's return;
* ``best_fail``: the best return of a trajectory that ends without reaching them (it may
  reach some targets first);
* ``margin = best_solve - best_fail``: positive when solving is the optimum the search can
  see. A search is a lower bound on both sides, so a positive margin is evidence, not proof;
  a negative one is proof that the objective prefers failing.

The reward is the env's: ``r = ⟨φ(S, A), w(T)⟩`` (:mod:`bbrl.features`), the field's cost over
the block plus ``B`` per target newly reached, on the feasible placements of the run's
physics, placed exactly.

``python -m bbrl.objective [--width 32] [--out FILE] [OVERRIDE ...]`` composes the training
config (``conf/config.yaml``) with Hydra overrides (``features.reach_bonus=0`` for the
paper's field alone, ``agent.gamma=0.8``, ``physics=rbe``, ``tasks.names=[t07_twin_towers]``)
and prints the table; ``--out`` writes it as JSON (committed:
``outputs/reference/objective/``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bbrl import features
from bbrl import geometry as geo
from bbrl.assembly import Assembly, Physics
from bbrl.features import FeatureSpec
from bbrl.geometry import Block
from bbrl.tasks import Task, load_known_solutions

SOLVED, MAX_BLOCKS, DEAD_END = "solved", "max_blocks", "dead_end"


@dataclass(frozen=True)
class Trajectory:
    """A sequence of placements from the empty assembly, its discounted return and how it ended."""

    blocks: tuple[Block, ...]
    ret: float
    outcome: str

    def as_dict(self) -> dict[str, object]:
        return {
            "return": round(self.ret, 4),
            "outcome": self.outcome,
            "n_blocks": len(self.blocks),
            "placements": [b.as_dict() for b in self.blocks],
        }


@dataclass(frozen=True)
class ObjectiveRow:
    """One task's line of the check."""

    task: str
    best_solve: Trajectory | None
    best_fail: Trajectory | None
    known_solution_return: float | None
    seconds: float

    @property
    def margin(self) -> float | None:
        if self.best_solve is None or self.best_fail is None:
            return None
        return self.best_solve.ret - self.best_fail.ret

    def as_dict(self) -> dict[str, object]:
        return {
            "task": self.task,
            "best_solve": self.best_solve.as_dict() if self.best_solve else None,
            "best_fail": self.best_fail.as_dict() if self.best_fail else None,
            "known_solution_return": None
            if self.known_solution_return is None
            else round(self.known_solution_return, 4),
            "margin": None if self.margin is None else round(self.margin, 4),
            "seconds": round(self.seconds, 2),
        }


def step_rewards(assembly: Assembly, polygons: np.ndarray, field: np.ndarray,
                 spec: FeatureSpec) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Rewards of placing each polygon ``(k, 4, 2)`` on ``assembly`` (``field`` = w(T)), and targets newly reached."""
    missing = assembly.task.target_array[~assembly.reached()]
    reach = geo.contains_points(polygons, missing).sum(1) if len(missing) else np.zeros(len(polygons), np.int64)
    images = features.rasterize(polygons, spec)
    return features.rewards(images, field, reach).astype(np.float64), reach


def trajectory_return(task: Task, blocks: list[Block] | tuple[Block, ...], spec: FeatureSpec, gamma: float) -> float:
    """Discounted return of placing ``blocks`` in order (the env's reward, exact placement)."""
    field = features.reward_field(task, spec)
    a, ret = Assembly(task), 0.0
    for k, b in enumerate(blocks):
        r, _ = step_rewards(a, b.polygon[None], field, spec)
        ret += gamma**k * float(r[0])
        a = a.add(b)
    return ret


def _key(blocks: tuple[Block, ...]) -> frozenset:
    return frozenset((b.shape, round(b.pose.x, 6), round(b.pose.z, 6), round(b.pose.theta % 360, 4)) for b in blocks)


def search(task: Task, physics: Physics, spec: FeatureSpec, gamma: float, width: int = 32) -> ObjectiveRow:
    """Return-maximising beam search: the best solving and the best failing trajectory it finds.

    Each level expands every kept state by all its feasible placements, records the children
    that end (all targets reached: a solution; the block budget used: a failure) and keeps the
    ``width`` best-returning distinct children that go on; a kept state without a feasible
    placement is a dead end (a failure with the return it has).
    """
    t0 = time.perf_counter()
    field = features.reward_field(task, spec)
    beam: list[tuple[float, Assembly]] = [(0.0, Assembly(task))]
    best: dict[str, Trajectory | None] = {"solve": None, "fail": None}

    def offer(kind: str, t: Trajectory) -> None:
        cur = best[kind]
        if cur is None or t.ret > cur.ret + 1e-12:
            best[kind] = t

    for depth in range(task.max_blocks):
        children: dict[frozenset, tuple[float, Assembly]] = {}
        for ret, a in beam:
            fs = a.feasible(physics)
            if len(fs) == 0:
                offer("fail", Trajectory(a.blocks, ret, DEAD_END))
                continue
            cands = fs.candidates
            r, reach = step_rewards(a, cands.polygon, field, spec)
            n_missing = int((~a.reached()).sum())
            for i in range(len(cands)):
                child = a.add(cands.placement(i).block)
                cret = ret + gamma**depth * float(r[i])
                if reach[i] == n_missing:
                    offer("solve", Trajectory(child.blocks, cret, SOLVED))
                elif len(child) >= task.max_blocks:
                    offer("fail", Trajectory(child.blocks, cret, MAX_BLOCKS))
                else:
                    k = _key(child.blocks)
                    if k not in children or children[k][0] < cret:
                        children[k] = (cret, child)
        beam = sorted(children.values(), key=lambda c: -c[0])[:width]
        if not beam:
            break
    known = load_known_solutions().get(task.name)
    known_ret = trajectory_return(task, known, spec, gamma) if known else None
    solve = best["solve"]
    if known and known_ret is not None and (solve is None or known_ret > solve.ret):
        solve = Trajectory(tuple(known), known_ret, SOLVED)
    return ObjectiveRow(task.name, solve, best["fail"], known_ret, time.perf_counter() - t0)


def check(tasks: list[Task], physics: Physics, spec: FeatureSpec, gamma: float, width: int = 32,
          progress: bool = False) -> list[ObjectiveRow]:  # fmt: skip
    """:func:`search` on every task."""
    from bbrl.progress import progress_bar

    rows = []
    with progress_bar(len(tasks), "objective", enabled=progress) as bar:
        for t in tasks:
            rows.append(search(t, physics, spec, gamma, width))
            bar.update()
    return rows


def table(rows: list[ObjectiveRow]) -> str:
    def f(x: float | None) -> str:
        return f"{x:8.3f}" if x is not None else f"{'-':>8s}"

    lines = [f"{'task':22s} {'solve':>8s} {'known':>8s} {'fail':>8s} {'(how)':>16s} {'margin':>8s}"]
    for r in rows:
        how = f"{r.best_fail.outcome} {len(r.best_fail.blocks)}" if r.best_fail else "-"
        lines.append(
            f"{r.task:22s} {f(r.best_solve.ret if r.best_solve else None)} {f(r.known_solution_return)} "
            f"{f(r.best_fail.ret if r.best_fail else None)} {how:>16s} {f(r.margin)}"
        )
    margins = [r.margin for r in rows if r.margin is not None]
    if margins:
        worst = min(rows, key=lambda r: r.margin if r.margin is not None else np.inf)
        lines.append(f"smallest margin {min(margins):.3f} ({worst.task}); solving is best on "
                     f"{sum(m > 0 for m in margins)} of {len(rows)} tasks")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bbrl.objective", description=__doc__.split("\n\n")[0])
    parser.add_argument("--width", type=int, default=32, help="beam width (>= 16 for the check)")
    parser.add_argument("--out", type=Path, default=None, help="write the table as JSON")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/config.yaml")
    args = parser.parse_args(argv)
    from hydra import compose, initialize_config_dir

    from bbrl import config

    config.register()
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=list(args.overrides))
    spec = config.features_from(cfg.features)
    physics = config.physics_from(cfg.env.physics)
    gamma = float(cfg.agent.gamma)
    tasks = config.tasks_from(cfg.tasks)
    rows = check(tasks, physics, spec, gamma, args.width, progress=sys.stderr.isatty())
    print(f"gamma {gamma}, C {spec.cost}, sigma {spec.sigma}, B {spec.reach_bonus}, width {args.width}")
    print(table(rows))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({
            "command": "python -m bbrl.objective " + " ".join(argv if argv is not None else sys.argv[1:]),
            "gamma": gamma, "cost": spec.cost, "sigma": spec.sigma, "reach_bonus": spec.reach_bonus,
            "width": args.width,
            "rows": [r.as_dict() for r in rows],
        }, indent=1) + "\n", encoding="utf-8")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
