"""Beam search over feasible placements: the no-learning reference planner.

Breadth-first in the number of blocks, so the first depth at which some state reaches all
targets is the fewest blocks found. At each depth every state of the beam is expanded by
all its feasible placements; children are ranked by (targets reached, then the distance
from the nearest unreached target to the structure: one target at a time) and the best
``width`` distinct states are kept (a mirror image counts as the same state on a
mirror-symmetric task). Among the plans that solve the task, the one whose smallest
stability margin along the whole sequence is largest wins, and with an engine check
(:class:`EngineCheck`, the default of :func:`best_plan`) only a plan that stands in the
rigid-body engine after every placement counts; a plan one block longer wins only if that
smallest margin is clearly larger (robust sequences for a real robot: a fragile
intermediate state falls as surely as a fragile final one). The search is deterministic:
ties keep enumeration order. ``SearchResult.margin`` is that smallest margin along the plan.

Pure numpy/scipy and pymunk, no torch: the benchmark's known solutions come from here
(``python -m bbrl.search``), and :mod:`bbrl.planners` wraps it as an environment policy.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import itertools
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from bbrl import geometry as geo
from bbrl.assembly import Assembly, Physics
from bbrl.geometry import Array, Block, Pose
from bbrl.placements import ActionSet, feasible_placements
from bbrl.progress import progress_bar
from bbrl.stability import MARGIN_CAP
from bbrl.tasks import KNOWN_SOLUTIONS, Task, benchmark, load_known_solutions, store_known_solutions
from bbrl.world import DEFAULT_SETTINGS, EngineSettings, World


@dataclass(frozen=True)
class SearchResult:
    """Outcome of a search on one task.

    ``stands``: whether the plan stands in the rigid-body engine after every placement
    (:class:`EngineCheck`; ``None`` when it was not checked). ``fewest``: the fewest blocks of
    any acceptable plan the search found (standing, when checked), which the chosen plan
    exceeds by at most one block.
    """

    task: str
    solved: bool
    blocks: tuple[Block, ...]
    margin: float
    expanded: int
    seconds: float
    width: int
    stands: bool | None = None
    fewest: int = 0

    def as_dict(self) -> dict[str, object]:
        return {
            "task": self.task,
            "solved": self.solved,
            "n_blocks": len(self.blocks),
            "margin": round(self.margin, 6),
            "stands": self.stands,
            "expanded": self.expanded,
            "seconds": round(self.seconds, 3),
            "width": self.width,
            "placements": [b.as_dict() for b in self.blocks],
        }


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


def _polygon_keys(shape: NDArray[np.int64], polygons: Array) -> list[tuple[int, ...]]:
    """One hashable key per polygon ``(K, v, 2)``: its shape index and its vertices to 1e-5, in sorted order.

    Equal for identical polygons of the same shape whatever their vertex order.
    """
    q = np.round(polygons * 1e5).astype(np.int64)
    v = np.sort(q[..., 0] * (1 << 31) + q[..., 1], axis=1)  # one integer per vertex (|q| < 2**30)
    return list(map(tuple, np.concatenate([np.asarray(shape, np.int64)[:, None], v], 1).tolist()))


_MIRROR = np.array([-1.0, 1.0])


def state_key(blocks: tuple[Block, ...], mirror: bool = False) -> frozenset:
    """The set of placed polygons (placement order does not matter); with ``mirror``, of their images under x → −x."""
    if not blocks:
        return frozenset()
    shape = np.array([geo.SHAPE_NAMES.index(b.shape) for b in blocks])
    polygons = np.stack([b.polygon for b in blocks])
    return frozenset(_polygon_keys(shape, polygons * _MIRROR if mirror else polygons))


def mirror_symmetric(task: Task, actions: ActionSet) -> bool:
    """Whether the task, its shapes and the action set are invariant under ``x → −x``.

    Then a state and its mirror image are equally good (mirrored feasible placements, equal
    margins, the mirrored targets reached), and the search keeps only one of the two.
    """

    def same(rows: Array) -> bool:  # the set of rows is invariant when the first column changes sign
        rows = np.asarray(rows, np.float64).reshape(len(rows), -1)
        flipped = rows * np.r_[-1.0, np.ones(rows.shape[1] - 1)]
        return sorted(map(tuple, np.round(rows, 6).tolist())) == sorted(map(tuple, np.round(flipped, 6).tolist()))

    obstacles = [(o.x, o.z, o.size) for o in task.obstacles]
    return (
        same(task.target_array)
        and (not obstacles or same(np.array(obstacles)))
        and same(actions.floor_x)
        and same(np.asarray(actions.offsets))
        and all(same(geo.SHAPES[s].vertices) for s in task.shapes)
    )


class Noise(Protocol):
    """A placement noise model (:class:`bbrl.backend.PlacementNoise`): one seeded draw of a block's error."""

    def apply(self, block: Block, rng: np.random.Generator) -> Block: ...


class Snap(Protocol):
    """Where the closed loop commands a planned block on a settled (drifted) structure; ``None``: nowhere near."""

    def __call__(self, settled: tuple[Block, ...], planned: Block) -> Block | None: ...


def nearest_candidate(params: Array, block: Block) -> tuple[int, float, float]:
    """The candidate row ``(shape, x, z, theta)`` closest to ``block``: ``(index, distance, turn in degrees)``.

    Distance is ``|dx| + |dz|`` (infinite when no row has the block's shape); the turn is taken
    modulo the shape's symmetry (a square turned by 90 degrees is the same block).
    """
    same = params[:, 0] == geo.SHAPE_NAMES.index(block.shape)
    d = np.abs(params[:, 1] - block.pose.x) + np.abs(params[:, 2] - block.pose.z)
    d_theta = np.abs(((params[:, 3] - block.pose.theta + 180.0) % 360.0) - 180.0) / 360.0
    d = np.where(same, d, np.inf)
    best = int(np.argmin(d + d_theta))
    if not np.isfinite(d[best]):
        return 0, float("inf"), float("inf")
    sym = geo.SHAPES[block.shape].symmetry_deg
    turn = abs(((params[best, 3] - block.pose.theta + sym / 2) % sym) - sym / 2)
    return best, float(d[best]), float(turn)


@dataclass(frozen=True)
class ClosedLoopSnap:
    """Where the closed loop (:class:`bbrl.planners.BeamPolicy`) commands a planned block.

    The feasible candidate of the settled structure nearest to it, if within ``tolerance``
    (block units) and ``angle_tolerance_deg``.
    """

    task: Task
    physics: Physics
    tolerance: float = 0.1
    angle_tolerance_deg: float = 5.0

    def __call__(self, settled: tuple[Block, ...], planned: Block) -> Block | None:
        c = Assembly(self.task, tuple(settled)).feasible(self.physics).candidates
        if len(c) == 0:
            return None
        i, dist, turn = nearest_candidate(np.column_stack([c.shape, c.pose]), planned)
        if dist > self.tolerance or turn > self.angle_tolerance_deg:
            return None
        return c.placement(i).block


class EngineCheck:
    """Whether a plan stands in the rigid-body engine (:mod:`bbrl.world`) after every placement.

    The plan's first ``len(start)`` blocks are the start state as given (an observed state, or
    nothing); each later block is released as planned under the engine's release protocol and
    settled. With ``noise`` and ``draws > 0``, the plan must also stand in at least
    ``min_fraction`` of ``draws`` open-loop noisy replays (each block released at its planned
    pose plus one draw; draw ``d`` of block ``k`` comes from the seed ``(seed, d, k)``, so every
    plan meets the same draws). With ``snap`` (:class:`ClosedLoopSnap`) the noisy replays are closed
    loop: each block is commanded where the closed loop would put it on the drifted structure
    (the feasible candidate nearest to the planned block), and a block with no such candidate
    counts as a failed draw (a drift that uncovers a target does not: the closed loop goes on
    building). The task's obstacles are not in the engine world: they are
    regions to keep clear, not supports (as in :func:`bbrl.certify.stands`; a t13 keystone that
    slid onto its obstacle would otherwise count as standing). Settled states are cached by
    draw and plan prefix, so plans that share a prefix share its settles (a world reset to a
    settled state continues exactly like the world that settled it).
    """

    def __init__(self, settings: EngineSettings, start: tuple[Block, ...] = (), noise: Noise | None = None,
                 draws: int = 0, min_fraction: float = 0.9, seed: int = 0,
                 snap: Snap | None = None) -> None:  # fmt: skip
        self.settings = settings
        self.noise, self.draws, self.min_fraction, self.seed = noise, int(draws), float(min_fraction), int(seed)
        self.snap = snap
        self._start = len(start)
        self._settled: dict[tuple[int, tuple[Block, ...]], tuple[Block, ...] | None] = {}
        self._root = tuple(start)
        self.placements = 0  #: engine placements run so far (the cost of the checks)

    def stands_exactly(self, blocks: tuple[Block, ...]) -> bool:
        """Whether every placement after the start state keeps all blocks standing, each placed exactly."""
        return self._replay(blocks, -1)

    def stands(self, blocks: tuple[Block, ...]) -> bool:
        """:meth:`stands_exactly`, and in at least ``min_fraction`` of the noisy draws (if any)."""
        if not self.stands_exactly(blocks):
            return False
        if self.noise is None or self.draws <= 0:
            return True
        need = int(np.ceil(self.min_fraction * self.draws - 1e-9))
        standing = 0
        for d in range(self.draws):
            standing += self._replay(blocks, d)
            if standing >= need or standing + self.draws - d - 1 < need:
                break
        return standing >= need

    def _replay(self, blocks: tuple[Block, ...], draw: int) -> bool:
        k = len(blocks)
        while k > self._start and (draw, blocks[:k]) not in self._settled:
            k -= 1
        settled = self._root if k <= self._start else self._settled[(draw, blocks[:k])]
        if settled is None:
            return False
        world = World(self.settings)
        world.reset(settled)
        for j in range(max(k, self._start), len(blocks)):
            self.placements += 1
            command, noisy = blocks[j], None
            if draw >= 0 and self.noise is not None:
                if self.snap is not None:
                    snapped = self.snap(world.blocks, blocks[j])
                    if snapped is None:  # the closed loop would have to plan again: not this plan
                        self._settled[(draw, blocks[: j + 1])] = None
                        return False
                    command = snapped
                noisy = self.noise.apply(command, np.random.default_rng((self.seed, draw, j)))
            fell = world.place(command, noisy).collapsed
            self._settled[(draw, blocks[: j + 1])] = None if fell else world.blocks
            if fell:
                return False
        return True


@dataclass(frozen=True)
class _Node:
    """A beam state: its blocks, their polygons, its key (and its mirror image's), each target's distance."""

    blocks: tuple[Block, ...]
    polygons: Array
    key: frozenset
    mirror: frozenset | None
    dist: Array


@dataclass(frozen=True)
class _Plan:
    blocks: tuple[Block, ...]
    margin: float
    stands: bool | None  # None: not checked in the engine


def _preferred(best: _Plan | None, new: _Plan, margin_gain: float) -> _Plan:
    """The better of a plan and a longer one: standing first, then the longer only if ``margin_gain`` more robust."""
    if best is None or (new.stands and not best.stands):
        return new
    if best.stands and not new.stands:
        return best
    return new if new.margin >= best.margin + margin_gain else best


def _by_margin(solving: list[_Node], path_margin: _PathMargins, start: int) -> Iterator[tuple[int, float]]:
    """The solving states' indices with their path margins, largest margin first (ties: enumeration order).

    Lazily, by bound: a state's path margin is at most its parent's, so states are admitted in
    order of their parent's path margin and each final margin (one LP) is computed only while
    it could still come first: the order is the same as computing them all.
    """
    bounds = np.array([path_margin(s.blocks[:-1], start) for s in solving])
    order = iter(np.argsort(-bounds, kind="stable").tolist())
    heap: list[tuple[float, int]] = []
    upcoming = next(order, None)
    while upcoming is not None or heap:
        while upcoming is not None and (not heap or bounds[upcoming] >= -heap[0][0]):
            heapq.heappush(heap, (-path_margin(solving[upcoming].blocks, start), upcoming))
            upcoming = next(order, None)
        m, i = heapq.heappop(heap)
        yield i, -m


def _pick(solving: list[_Node], path_margin: _PathMargins, start: int, engine: EngineCheck | None,
          max_checks: int) -> _Plan:  # fmt: skip
    """The solving state of largest path margin (ties: enumeration order) that stands in the engine.

    At most ``max_checks`` of them, in margin order, are replayed in the engine; when none
    stands, the first in that order that stands when placed exactly (else the first) is
    returned with ``stands=False``.
    """
    ranked = _by_margin(solving, path_margin, start)
    if engine is None:
        i, m = next(ranked)
        return _Plan(solving[i].blocks, m, None)
    checked = []
    for i, m in itertools.islice(ranked, max_checks):
        if engine.stands(solving[i].blocks):
            return _Plan(solving[i].blocks, m, True)
        checked.append((i, m))
    # none stands (under noise): the first that at least stands when placed exactly, else the first
    exact = [(i, m) for i, m in checked if engine.stands_exactly(solving[i].blocks)]
    i, m = (exact or checked)[0]
    return _Plan(solving[i].blocks, m, False)


#: Directions of the points around a target that a deep reach must cover too (``reach_margin``).
_RING = np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], 1)


def reach_points(targets: Array, reach_margin: float) -> Array:
    """The points that must be covered for the targets ``(T, 2)`` to count as reached: ``(T, P, 2)``.

    ``P = 1`` (the target itself) when ``reach_margin`` is 0; otherwise the target and eight
    points around it at that distance, so that a target on an edge or a corner of the
    structure, which the smallest placement error uncovers, does not count.
    """
    if reach_margin <= 0:
        return targets[:, None, :]
    return np.concatenate([targets[:, None, :], targets[:, None, :] + reach_margin * _RING[None]], 1)


def _target_distances(points: Array, polygons: Array) -> Array:
    """Distance of every reach point ``(T, P, 2)`` to the polygons ``(k, v, 2)``, the smallest over them: ``(T, P)``."""
    t, p = points.shape[:2]
    return geo.point_polygon_distance(points.reshape(-1, 2), polygons).min(0).reshape(t, p)


def beam_search(
    task: Task,
    physics: Physics = Physics(),
    width: int = 64,
    max_blocks: int | None = None,
    per_parent: int | None = None,
    start: Assembly | None = None,
    extra_blocks: int = 1,
    margin_gain: float = 0.05,
    engine: EngineCheck | None = None,
    max_checks: int = 16,
    reach_margin: float = 0.0,
) -> SearchResult:
    """Fewest-blocks beam search from ``start`` (default: the empty assembly), robust along the way.

    The result's ``blocks`` are the whole assembly (``start``'s blocks first). The search
    goes at most ``max_blocks`` (default ``task.max_blocks``) blocks deep in total.

    ``per_parent`` caps how many children of one state enter the next beam (default
    ``max(2, width // 8)``), which keeps the beam diverse instead of filling it with
    near-copies of one promising but dead-end state. On a mirror-symmetric task
    (:func:`mirror_symmetric`) from a mirror-symmetric start, a state whose mirror image is
    already in the beam is dropped, so the beam holds twice as many distinct structures.

    Among the solving states found at one depth, the plan whose *smallest* margin along the
    whole sequence (after every placement, not only the last) is largest wins; with
    ``engine``, the first of them in that order (at most ``max_checks``) that stands in the
    rigid-body engine after every placement. The search goes on until a plan stands (or the
    depth limit), then for up to ``extra_blocks`` more depths, and takes a longer plan only
    if it stands where the shorter does not, or its smallest margin is larger by at least
    ``margin_gain``: one block more may buy a structure that never passes through a fragile
    state. With ``reach_margin > 0`` a target is reached only when the structure also covers
    the points around it at that distance (:func:`reach_points`).
    """
    cap = max(2, width // 8) if per_parent is None else per_parent
    t0 = time.perf_counter()
    points = reach_points(task.target_array, reach_margin)
    limit = task.max_blocks if max_blocks is None else max_blocks
    root = Assembly(task) if start is None else start
    path_margin = _PathMargins(task, physics)
    dist0 = points[..., 1].copy()  # distance to the floor
    if len(root):
        dist0 = np.minimum(dist0, _target_distances(points, root.polygons))
    if len(root) and (dist0 <= geo.EXACT_TOL).all():
        return SearchResult(task.name, True, root.blocks, root.stability(physics).margin, 0, 0.0, width,
                            None if engine is None else True, len(root))  # fmt: skip
    key0 = state_key(root.blocks)
    mirror0 = state_key(root.blocks, mirror=True)
    symmetric = mirror0 == key0 and mirror_symmetric(task, physics.actions)
    beam = [_Node(root.blocks, root.polygons.reshape(-1, 4, 2), key0, mirror0 if symmetric else None, dist0)]
    expanded = 0
    best: _Plan | None = None
    fewest = 0
    extra_left = extra_blocks
    for _depth in range(limit - len(root)):
        children, solving = _expand(beam, task, physics, cap, points)
        expanded += len(beam)
        if solving:
            pick = _pick(solving, path_margin, len(root), engine, max_checks)
            if best is None or (pick.stands and not best.stands):
                fewest = len(pick.blocks)  # the fewest blocks of a plan as acceptable as the best
            best = _preferred(best, pick, margin_gain)
        if best is not None and best.stands is not False:
            if extra_left <= 0:
                break
            extra_left -= 1
        if not children:
            break
        children.sort(key=lambda c: (c[0], c[1]))
        beam = [c[2] for c in children[:width]]
    seconds = time.perf_counter() - t0
    if best is None:
        return SearchResult(task.name, False, (), 0.0, expanded, seconds, width, None, 0)
    return SearchResult(task.name, True, best.blocks, best.margin, expanded, seconds, width, best.stands, fewest)


def _expand(beam: list[_Node], task: Task, physics: Physics, cap: int, points: Array
            ) -> tuple[list[tuple[float, int, _Node]], list[_Node]]:  # fmt: skip
    """Children of every beam state, ranked by score (with enumeration order), and the solving ones.

    Children are ranked by (targets reached, then the distance from the nearest unreached
    target to the structure, then a small pull towards unreached targets); at most ``cap``
    unsolved children per parent are kept, duplicates (and mirror images) dropped. A target's
    distance is that of its farthest reach point (:func:`reach_points`).
    """
    obstacles = task.obstacle_polygons
    n_targets, n_points = points.shape[:2]
    children: list[tuple[float, int, _Node]] = []
    seen: set[frozenset] = set()
    solving: list[_Node] = []
    for node in beam:
        c = feasible_placements(node.polygons, task.shapes, obstacles, physics.actions, physics.contact).candidates
        if len(c) == 0:
            continue
        d_new = geo.point_polygon_distance(points.reshape(-1, 2), c.polygon).reshape(-1, n_targets, n_points)
        d_child = np.minimum(node.dist[None], d_new)  # (K, T, P)
        reached = (d_child <= geo.EXACT_TOL).all(2)  # (K, T)
        n_reached = reached.sum(1)
        # One target at a time: the distance to the nearest unreached one. A summed distance
        # ranks every split of the blocks between far-apart targets alike, and the beam fills
        # with products of a few partial structures per target (t07, t14 failed that way).
        h = np.where(reached, np.inf, d_child.max(2)).min(1)
        h = np.where(np.isfinite(h), h, 0.0)
        # Tie-break towards blocks near an unreached target (a far block adds nothing).
        unreached = ~(node.dist <= geo.EXACT_TOL).all(1)
        near = d_new.max(2)[:, unreached].min(1) if unreached.any() else np.zeros(len(c))
        score = -1000.0 * n_reached + h + 0.01 * near
        taken = 0
        keys = _polygon_keys(c.shape, c.polygon)
        mirrors = _polygon_keys(c.shape, c.polygon * _MIRROR) if node.mirror is not None else None
        for i in np.argsort(score, kind="stable"):
            if taken >= cap and n_reached[i] < n_targets:
                break
            key = node.key | {keys[i]}
            if key in seen:
                continue
            seen.add(key)
            mirror = None
            if node.mirror is not None and mirrors is not None:
                mirror = node.mirror | {mirrors[i]}
                seen.add(mirror)
            polygons = np.concatenate([node.polygons, c.polygon[i : i + 1]])
            child = _Node((*node.blocks, c.placement(int(i)).block), polygons, key, mirror, d_child[i])
            if n_reached[i] == n_targets:
                solving.append(child)
                continue  # a solved state is an end, not a parent
            children.append((float(score[i]), len(children), child))
            taken += 1
    return children, solving


def greedy_reward(task: Task, physics: Physics = Physics(), start: Assembly | None = None,
                  engine: EngineCheck | None = None, reach_margin: float = 0.0) -> SearchResult:  # fmt: skip
    """Greedy rollout on the reward: always the placement with the largest ``⟨φ(S, A), w(T)⟩`` (field cost + reach).

    It ends when every target is reached (with ``reach_margin``, as in :func:`beam_search`).
    """
    from bbrl import features

    t0 = time.perf_counter()
    spec = features.FeatureSpec()
    field = features.reward_field(task, spec)
    state = Assembly(task) if start is None else start
    points = reach_points(task.target_array, reach_margin)

    def done(a: Assembly) -> bool:
        if reach_margin <= 0:
            return a.solved()  # the env's test: a target lies in or on a block (no contact distance)
        return len(a) > 0 and bool((_target_distances(points, a.polygons) <= geo.EXACT_TOL).all())

    expanded = 0
    while not done(state) and len(state) < task.max_blocks:
        c = state.feasible(physics).candidates
        expanded += 1
        if len(c) == 0:
            break
        missing = task.target_array[~state.reached()]
        reach = geo.contains_points(c.polygon, missing).sum(1) if len(missing) else np.zeros(len(c))
        r = features.rewards(features.rasterize(c.polygon, spec), field, reach)
        state = state.add(c.placement(int(np.argmax(r))).block)
    solved = done(state)
    margin = _PathMargins(task, physics)(state.blocks, 0 if start is None else len(start)) if solved else 0.0
    stands = engine.stands(state.blocks) if solved and engine is not None else None
    return SearchResult(task.name, solved, state.blocks if solved else (), margin, expanded,
                        time.perf_counter() - t0, 1, stands, len(state) if solved else 0)  # fmt: skip


def best_plan(
    task: Task,
    physics: Physics = Physics(),
    width: int = 128,
    start: Assembly | None = None,
    engine: EngineSettings | None = DEFAULT_SETTINGS,
    max_width: int | None = None,
    reach_margin: float = 0.0,
    noise: Noise | None = None,
    draws: int = 0,
    min_fraction: float = 0.9,
    snap: Snap | None = None,
    max_blocks: int | None = None,
) -> SearchResult:
    """The best plan of three searches: standing in the engine, fewest blocks, unless one more buys margin.

    Beam search with and without the per-parent cap, and the greedy rollout on the shaped
    reward: none dominates on the benchmark (the cap helps towers and hurts some spans; on
    two far-apart towers the greedy rollout finds a plan where both beams fail). With
    ``engine`` (the default), every plan is replayed in the rigid-body engine and one that
    stands after every placement wins over one that does not. When no search finds a
    standing plan, the beams run again twice as wide, up to ``max_width`` (default ``2 width``).
    With ``reach_margin`` every target must be covered with that margin
    (:func:`reach_points`; no wider beam); when no plan does, the searches run again without it. With
    ``noise`` and ``draws``, a standing plan must also stand in ``min_fraction`` of that many
    noisy replays (:class:`EngineCheck`; closed loop with ``snap``). ``max_blocks`` limits the beams'
    depth (default: the task's budget; the greedy rollout keeps the budget).
    """
    check = None
    if engine is not None:
        check = EngineCheck(engine, () if start is None else start.blocks, noise, draws, min_fraction, snap=snap)
    greedy = greedy_reward(task, physics, start=start, engine=check, reach_margin=reach_margin)
    runs: list[SearchResult] = []
    # a wider beam for a deep reach would double the cost on tasks that have none (t06, t11)
    w, top = width, width if reach_margin > 0 else 2 * width if max_width is None else max_width
    while True:
        runs += [beam_search(task, physics, width=w, max_blocks=max_blocks, start=start, engine=check,
                             reach_margin=reach_margin),
                 beam_search(task, physics, width=w, max_blocks=max_blocks, per_parent=w, start=start, engine=check,
                             reach_margin=reach_margin)]  # fmt: skip
        if any(r.solved and r.stands is not False for r in [*runs, greedy]) or 2 * w > top:
            break
        w *= 2
    runs.append(greedy)
    best = _most_robust(runs)
    if not best.solved and reach_margin > 0:
        shallow = best_plan(task, physics, width, start, engine, max_width, 0.0, noise, draws, min_fraction, snap,
                            max_blocks)  # fmt: skip
        return dataclasses.replace(shallow, expanded=shallow.expanded + sum(r.expanded for r in runs),
                                   seconds=shallow.seconds + sum(r.seconds for r in runs))  # fmt: skip
    return SearchResult(best.task, best.solved, best.blocks, best.margin, sum(r.expanded for r in runs),
                        sum(r.seconds for r in runs), w, best.stands, best.fewest)  # fmt: skip


class PlanError(ValueError):
    """A given plan is not a valid, feasible, solving sequence of the action set (the message says where)."""


def verify_plan(task: Task, blocks: list[Block] | tuple[Block, ...], physics: Physics = Physics(),
                engine: EngineSettings | None = DEFAULT_SETTINGS, tolerance: float = 1e-3) -> SearchResult:  # fmt: skip
    """A plan built by hand, checked as the search checks its own: a :class:`SearchResult` for it.

    Every block must be a feasible placement of the state before it (the nearest feasible
    candidate within ``tolerance`` on ``|dx| + |dz|`` and turned by at most 0.01 degrees; the
    candidate's exact pose is kept, so a plan written to four decimals stores the action set's
    poses), the last state
    must reach every target, and with ``engine`` the plan is replayed in the engine
    (:class:`EngineCheck`, exact placement: ``stands``). ``margin`` is the smallest margin along it.

    Raises:
        PlanError: a block has no feasible candidate at its pose, or the plan does not reach the targets.
    """
    t0 = time.perf_counter()
    state = Assembly(task)
    for k, b in enumerate(blocks):
        c = state.feasible(physics).candidates
        if len(c) == 0:
            raise PlanError(f"{task.name}: block {k} ({b.shape} at {b.pose}): the state before it has no feasible "
                            f"placement")  # fmt: skip
        i, dist, turn = nearest_candidate(np.column_stack([c.shape, c.pose]), b)
        if dist > tolerance or turn > 0.01:
            raise PlanError(f"{task.name}: block {k} ({b.shape} at {b.pose}) is not a feasible placement: the nearest "
                            f"feasible candidate lies {dist:.3g} away, turned by {turn:.3g} degrees")  # fmt: skip
        state = state.add(c.placement(i).block)
    if not state.solved():
        raise PlanError(f"{task.name}: the plan's {len(blocks)} blocks do not reach every target")
    stands = None if engine is None else EngineCheck(engine).stands_exactly(state.blocks)
    margin = _PathMargins(task, physics)(state.blocks)
    return SearchResult(task.name, True, state.blocks, margin, 0, time.perf_counter() - t0, 0, stands, len(blocks))


def read_plan(path: str | Path) -> tuple[str, list[Block]]:
    """A hand-built plan file: JSON ``{"task": NAME, "placements": [{"shape", "x", "z", "theta"}, ...]}``.

    Raises:
        PlanError: the file is not such an object (the message names the file and the field).
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PlanError(f"{path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("task"), str):
        raise PlanError(f"{path}: expected an object with a 'task' name and 'placements'")
    rows = data.get("placements")
    if not isinstance(rows, list) or not rows:
        raise PlanError(f"{path}: field 'placements': expected a non-empty list")
    blocks = []
    for k, row in enumerate(rows):
        try:
            blocks.append(Block(str(row["shape"]), Pose(float(row["x"]), float(row["z"]), float(row["theta"]))))
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanError(f"{path}: field 'placements[{k}]': expected shape, x, z, theta ({exc})") from None
    return data["task"], blocks


def _most_robust(results: list[SearchResult], margin_gain: float = 0.05) -> SearchResult:
    """The plan to take of several searches' results (an unsolved one when nothing solves).

    Standing plans first; then fewest blocks and largest path margin, and one block more than
    the fewest any search found only for ``margin_gain`` more margin (never two more).
    """
    pool = [r for r in results if r.solved]
    if not pool:
        return results[0]
    standing = [r for r in pool if r.stands is not False]
    pool = standing or pool
    fewest = min(r.fewest for r in pool)
    ranked = sorted((r for r in pool if len(r.blocks) <= fewest + 1), key=lambda r: (len(r.blocks), -r.margin))
    best = ranked[0]
    for r in ranked[1:]:
        if r.margin >= best.margin + margin_gain:
            best = r
    return best


def main(argv: list[str] | None = None) -> int:
    """``python -m bbrl.search [--width W] [--tasks t01 t02 …] [--write]``: solve benchmark tasks."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--max-width", type=int, default=None,
                    help="when no plan stands, search again twice as wide up to this width (default: --width, "
                         "no second search; every solvable task solves at 128, t06 has no plan)")  # fmt: skip
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or number prefixes (default: all 15)")
    ap.add_argument("--write", action="store_true", help=f"store the solutions in {KNOWN_SOLUTIONS}")
    ap.add_argument(
        "--replace",
        action="store_true",
        help="with --write: replace every stored solution (after a change of the physics default)",
    )
    ap.add_argument("--physics", default="robust", help="conf/physics/NAME.yaml: the contact model to plan with")
    ap.add_argument("--no-engine", action="store_true",
                    help="do not replay plans in the rigid-body engine (RBE alone decides)")  # fmt: skip
    ap.add_argument("--plan", type=Path, default=None,
                    help="verify a hand-built plan (JSON: task, placements) instead of searching: every block a "
                         "feasible placement, the targets reached, replayed in the engine; with --write stored "
                         "like a search result (--replace to replace a plan with fewer blocks)")  # fmt: skip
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
    engine = None if args.no_engine else DEFAULT_SETTINGS
    if args.plan is not None:
        return _store_plan(args, physics, engine)
    print(f"{'task':28s} {'solved':>6s} {'blocks':>6s} {'margin':>7s} {'stands':>6s} {'expanded':>8s} {'s':>7s}")
    t0 = time.perf_counter()
    with progress_bar(len(tasks), "search", unit="task") as bar:
        for task in tasks:
            r = best_plan(task, physics, width=args.width, engine=engine, max_width=args.max_width or args.width)
            results[task.name] = r.as_dict()
            stands = "-" if r.stands is None else "yes" if r.stands else "no"
            bar.write(f"{task.name:28s} {r.solved!s:>6s} {len(r.blocks):6d} {r.margin:7.3f} {stands:>6s} "
                      f"{r.expanded:8d} {r.seconds:7.2f}")  # fmt: skip
            bar.update()
            bar.set_postfix_str(f"solved {sum(v['solved'] for v in results.values())}/{len(results)}")
    print(f"solved {sum(v['solved'] for v in results.values())}/{len(results)}, standing in the engine "
          f"{sum(v['stands'] is True for v in results.values())}; {time.perf_counter() - t0:.1f} s")  # fmt: skip
    if args.write:
        hand = _hand_built()
        for name in [n for n in hand if n in results]:
            if args.replace:
                print(f"{name}: this search's plan replaces the hand-built solution (stored with: {hand[name]})")
                del hand[name]
            else:
                print(f"{name}: kept the hand-built solution (stored with: {hand[name]}); --replace overwrites it")
                del results[name]
        command = (f"python -m bbrl.search --width {args.width} --physics {args.physics}"
                   + (" --no-engine" if args.no_engine else "") + " --write")  # fmt: skip
        kept = store_known_solutions(results, _with_hand_built(command, hand), args.physics, replace=args.replace)
        stored = load_known_solutions()
        for name in kept:
            print(f"{name}: kept the stored solution ({len(stored[name])} blocks), this search's plan is not better")
    return 0


_HAND_BUILT = "; hand-built: "


def _hand_built() -> dict[str, str]:
    """The stored solutions written by hand (``--plan``): task name → the command that stored it."""
    if not KNOWN_SOLUTIONS.exists():
        return {}
    data = json.loads(KNOWN_SOLUTIONS.read_text(encoding="utf-8"))
    return {n: str(e["hand_built"]) for n, e in sorted(data.get("solutions", {}).items()) if e.get("hand_built")}


def _with_hand_built(command: str, hand: dict[str, str]) -> str:
    """The file's ``generated_by``: the search command, and which entries were written by hand."""
    return command + (_HAND_BUILT + ", ".join(sorted(hand)) if hand else "")


def _store_plan(args: argparse.Namespace, physics: Physics, engine: EngineSettings | None) -> int:
    """``--plan FILE``: verify a hand-built plan and, with ``--write``, store it."""
    try:
        name, blocks = read_plan(args.plan)
        task = {t.name: t for t in benchmark()}.get(name)
        if task is None:
            raise PlanError(f"{args.plan}: field 'task': {name!r} is not a benchmark task")
        r = verify_plan(task, blocks, physics, engine)
    except PlanError as exc:
        raise SystemExit(str(exc)) from None
    stands = "-" if r.stands is None else "yes" if r.stands else "no"
    print(f"{task.name}: hand-built plan of {len(r.blocks)} blocks, feasible at every step, targets reached; "
          f"margin {r.margin:.3f}; stands in the engine: {stands}")  # fmt: skip
    if r.stands is False:
        raise SystemExit(f"{task.name}: the plan falls in the engine when placed exactly; not stored")
    if args.write:
        command = f"python -m bbrl.search --physics {args.physics} --plan {args.plan} --write" + (
            " --replace" if args.replace else "")  # fmt: skip
        # the file's command stays the search's; the entry says where it came from
        data = json.loads(KNOWN_SOLUTIONS.read_text(encoding="utf-8")) if KNOWN_SOLUTIONS.exists() else {}
        searched = str(data.get("generated_by", command)).split(_HAND_BUILT)[0]
        hand = {**_hand_built(), task.name: command}
        kept = store_known_solutions({task.name: {**r.as_dict(), "hand_built": command}},
                                     _with_hand_built(searched, hand), args.physics, replace=args.replace)  # fmt: skip
        if kept:
            print(f"{task.name}: kept the stored solution (fewer blocks, or the same and a larger margin); "
                  f"--replace stores this one")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
