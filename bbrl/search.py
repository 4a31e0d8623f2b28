"""Beam search over feasible placements: the no-learning reference planner.

Breadth-first in the number of blocks, so the first depth at which some state reaches all
targets is the fewest blocks found. At each depth every state of the beam is expanded by
all its feasible placements; children are ranked by (targets reached, then the summed
distance from each unreached target to the structure) and the best ``width`` distinct
states are kept. Among the plans that solve the task, the one whose smallest stability
margin along the whole sequence is largest wins; a plan one block longer wins only if that
smallest margin is clearly larger (robust sequences for a real robot: a fragile
intermediate state falls as surely as a fragile final one). The search is deterministic:
ties keep enumeration order. ``SearchResult.margin`` is that smallest margin along the plan.

Pure numpy/scipy, no torch: the benchmark's known solutions come from here
(``python -m bbrl.search``), and :mod:`bbrl.planners` wraps it as an environment policy.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from bbrl import geometry as geo
from bbrl.assembly import Assembly, Physics
from bbrl.geometry import Array, Block
from bbrl.progress import progress_bar
from bbrl.stability import MARGIN_CAP
from bbrl.tasks import KNOWN_SOLUTIONS, Task, benchmark, load_known_solutions, store_known_solutions


def point_polygon_distance(points: Array, polys: Array) -> Array:
    """Euclidean distance from each point ``(m, 2)`` to each convex polygon ``(k, v, 2)``: ``(k, m)``."""
    f = geo.faces(polys)
    rel = points[None, :, None, :] - f.start[:, None, :, :]  # (k, m, v, 2)
    u = np.clip(np.einsum("kmvd,kvd->kmv", rel, f.tangent), 0.0, f.length[:, None, :])
    closest = f.start[:, None, :, :] + u[..., None] * f.tangent[:, None, :, :]
    d = np.linalg.norm(points[None, :, None, :] - closest, axis=-1).min(-1)
    inside = geo.contains_points(polys, points)
    return np.where(inside, 0.0, d)


@dataclass(frozen=True)
class SearchResult:
    """Outcome of a beam search on one task."""

    task: str
    solved: bool
    blocks: tuple[Block, ...]
    margin: float
    expanded: int
    seconds: float
    width: int

    def as_dict(self) -> dict[str, object]:
        return {
            "task": self.task,
            "solved": self.solved,
            "n_blocks": len(self.blocks),
            "margin": round(self.margin, 6),
            "expanded": self.expanded,
            "seconds": round(self.seconds, 3),
            "width": self.width,
            "placements": [b.as_dict() for b in self.blocks],
        }


def _state_key(blocks: tuple[Block, ...]) -> frozenset:
    return frozenset(geo.canonical_key(b.shape, b.polygon, 5) for b in blocks)


class _PathMargins:
    """Smallest RBE margin along a plan (every prefix), with prefix margins cached across one search."""

    def __init__(self, task: Task, physics: Physics) -> None:
        self.task, self.physics = task, physics
        self._cache: dict[tuple[Block, ...], float] = {}

    def __call__(self, blocks: tuple[Block, ...], start: int = 0) -> float:
        """``min`` of the margins after placements ``start+1 .. len(blocks)``."""
        out = MARGIN_CAP
        for k in range(start + 1, len(blocks) + 1):
            key = blocks[:k]
            if key not in self._cache:
                self._cache[key] = Assembly(self.task, key).stability(self.physics, margin=True).margin
            out = min(out, self._cache[key])
        return out


def beam_search(
    task: Task,
    physics: Physics = Physics(),
    width: int = 64,
    max_blocks: int | None = None,
    per_parent: int | None = None,
    start: Assembly | None = None,
    extra_blocks: int = 1,
    margin_gain: float = 0.05,
) -> SearchResult:
    """Fewest-blocks beam search from ``start`` (default: the empty assembly), robust along the way.

    The result's ``blocks`` are the whole assembly (``start``'s blocks first). The search
    goes at most ``max_blocks`` (default ``task.max_blocks``) blocks deep in total.

    ``per_parent`` caps how many children of one state enter the next beam (default
    ``max(2, width // 8)``), which keeps the beam diverse instead of filling it with
    near-copies of one promising but dead-end state.

    Among the solving states found at the first solving depth, the plan whose *smallest*
    margin along the whole sequence (after every placement, not only the last) is largest
    wins. The search then goes on for up to ``extra_blocks`` more depths and takes a longer
    solving plan only if its smallest margin is larger by at least ``margin_gain``: one block
    more may buy a structure that never passes through a fragile state.
    """
    cap = max(2, width // 8) if per_parent is None else per_parent
    t0 = time.perf_counter()
    targets = task.target_array
    limit = task.max_blocks if max_blocks is None else max_blocks
    root = Assembly(task) if start is None else start
    path_margin = _PathMargins(task, physics)
    if root.solved(physics.contact.tol):
        return SearchResult(task.name, True, root.blocks, root.stability(physics).margin, 0, 0.0, width)
    dist0 = targets[:, 1].copy()  # distance to the floor
    if len(root):
        dist0 = np.minimum(dist0, point_polygon_distance(targets, root.polygons).min(0))
    beam: list[tuple[Assembly, Array]] = [(root, dist0)]
    expanded = 0
    best: tuple[Assembly, float] | None = None  # the chosen solving state and its path margin
    extra_left = extra_blocks
    for _depth in range(limit - len(root)):
        children: list[tuple[float, int, Assembly, Array]] = []
        seen: set[frozenset] = set()
        solving: list[Assembly] = []
        order = 0
        for state, dist in beam:
            fs = state.feasible(physics)
            expanded += 1
            c = fs.candidates
            if len(c) == 0:
                continue
            d_new = point_polygon_distance(targets, c.polygon)  # (K, T)
            d_child = np.minimum(dist[None, :], d_new)
            reached = d_child <= geo.EXACT_TOL
            n_reached = reached.sum(1)
            h = np.where(reached, 0.0, d_child).sum(1)
            # Tie-break towards blocks near an unreached target (a far block adds nothing).
            unreached = dist > geo.EXACT_TOL
            near = d_new[:, unreached].min(1) if unreached.any() else np.zeros(len(c))
            score = -1000.0 * n_reached + h + 0.01 * near
            taken = 0
            for i in np.argsort(score, kind="stable"):
                if taken >= cap and n_reached[i] < len(targets):
                    break
                child = state.add(c.placement(int(i)).block)
                key = _state_key(child.blocks)
                if key in seen:
                    continue
                seen.add(key)
                if n_reached[i] == len(targets):
                    solving.append(child)
                    continue  # a solved state is an end, not a parent
                children.append((float(score[i]), order, child, d_child[i]))
                order += 1
                taken += 1
        if solving:
            margins = [path_margin(s.blocks, len(root)) for s in solving]
            k = int(np.argmax(margins))  # first of the largest: enumeration order breaks ties
            if best is None:
                best = (solving[k], margins[k])
            elif margins[k] >= best[1] + margin_gain:
                best = (solving[k], margins[k])
        if best is not None:
            if extra_left <= 0:
                break
            extra_left -= 1
        if not children:
            break
        children.sort(key=lambda c: (c[0], c[1]))
        beam = [(c[2], c[3]) for c in children[:width]]
    seconds = time.perf_counter() - t0
    if best is None:
        return SearchResult(task.name, False, (), 0.0, expanded, seconds, width)
    return SearchResult(task.name, True, best[0].blocks, best[1], expanded, seconds, width)


def greedy_reward(task: Task, physics: Physics = Physics(), start: Assembly | None = None) -> SearchResult:
    """Greedy rollout on the reward: always the placement with the largest ``⟨φ(S, A), w(T)⟩`` (field cost + reach)."""
    from bbrl import features

    t0 = time.perf_counter()
    spec = features.FeatureSpec()
    field = features.reward_field(task, spec)
    state = Assembly(task) if start is None else start
    expanded = 0
    while not state.solved(physics.contact.tol) and len(state) < task.max_blocks:
        c = state.feasible(physics).candidates
        expanded += 1
        if len(c) == 0:
            break
        missing = task.target_array[~state.reached()]
        reach = geo.contains_points(c.polygon, missing).sum(1) if len(missing) else np.zeros(len(c))
        r = features.rewards(features.rasterize(c.polygon, spec), field, reach)
        state = state.add(c.placement(int(np.argmax(r))).block)
    solved = state.solved(physics.contact.tol)
    margin = _PathMargins(task, physics)(state.blocks, 0 if start is None else len(start)) if solved else 0.0
    return SearchResult(task.name, solved, state.blocks if solved else (), margin, expanded,
                        time.perf_counter() - t0, 1)  # fmt: skip


def best_plan(
    task: Task, physics: Physics = Physics(), width: int = 128, start: Assembly | None = None
) -> SearchResult:
    """The best plan of three searches: fewest blocks, unless one more block buys ``margin_gain`` of path margin.

    Beam search with and without the per-parent cap, and the greedy rollout on the shaped
    reward: none dominates on the benchmark (the cap helps towers and hurts some spans; on
    two far-apart towers the greedy rollout finds a plan where both beams fail).
    """
    runs = [
        beam_search(task, physics, width=width, start=start),
        beam_search(task, physics, width=width, per_parent=width, start=start),
        greedy_reward(task, physics, start=start),
    ]
    total = sum(r.seconds for r in runs)
    solved = [r for r in runs if r.solved]
    best = _most_robust(solved) if solved else runs[0]
    return SearchResult(best.task, best.solved, best.blocks, best.margin, sum(r.expanded for r in runs), total, width)


def _most_robust(results: list[SearchResult], margin_gain: float = 0.05) -> SearchResult:
    """Fewest blocks then largest path margin; a plan one block longer only if its margin is ``margin_gain`` larger."""
    ranked = sorted(results, key=lambda r: (len(r.blocks), -r.margin))
    best = ranked[0]
    for r in ranked[1:]:
        if len(r.blocks) <= len(ranked[0].blocks) + 1 and r.margin >= best.margin + margin_gain:
            best = r
    return best


def main(argv: list[str] | None = None) -> int:
    """``python -m bbrl.search [--width W] [--tasks t01 t02 …] [--write]``: solve benchmark tasks."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or number prefixes (default: all 15)")
    ap.add_argument("--write", action="store_true", help=f"store the solutions in {KNOWN_SOLUTIONS}")
    ap.add_argument(
        "--replace",
        action="store_true",
        help="with --write: replace every stored solution (after a change of the physics default)",
    )
    ap.add_argument("--physics", default="robust", help="conf/physics/NAME.yaml: the contact model to plan with")
    args = ap.parse_args(argv)
    tasks = benchmark()
    if args.tasks:
        tasks = [t for t in tasks if t.name in args.tasks or t.name.split("_")[0] in args.tasks]
    from bbrl.config import physics_preset

    try:
        physics = physics_preset(args.physics)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    results = {}
    print(f"{'task':28s} {'solved':>6s} {'blocks':>6s} {'margin':>7s} {'expanded':>8s} {'s':>7s}")
    with progress_bar(len(tasks), "search", unit="task") as bar:
        for task in tasks:
            r = best_plan(task, physics, width=args.width)
            results[task.name] = r.as_dict()
            bar.write(f"{task.name:28s} {r.solved!s:>6s} {len(r.blocks):6d} {r.margin:7.3f} {r.expanded:8d} "
                      f"{r.seconds:7.2f}")  # fmt: skip
            bar.update()
            bar.set_postfix_str(f"solved {sum(v['solved'] for v in results.values())}/{len(results)}")
    if args.write:
        kept = store_known_solutions(
            results,
            f"python -m bbrl.search --width {args.width} --physics {args.physics} --write",
            args.physics,
            replace=args.replace,
        )
        stored = load_known_solutions()
        for name in kept:
            print(f"{name}: kept the stored solution ({len(stored[name])} blocks), this search's plan is not better")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
