"""Policies that need no learning, usable on :class:`bbrl.env.AssemblyEnv` like any TorchRL policy.

* :class:`RandomPolicy` — a uniformly random feasible placement;
* :class:`GreedyPolicy` — the placement with the best immediate reward ``⟨φ(S, A), w(T)⟩``
  (the field's cost plus the reach bonus);
* :class:`BeamPolicy` — follows a margin-aware beam-search plan (:mod:`bbrl.search`) on the
  observed state (its next block matched to the nearest feasible candidate) and replans
  when nothing matches (closed loop), so it also drives noisy and robot backends. This is
  the no-learning reference.

Each reads only the observation (``action_mask``, ``candidates``, ``reward_field``,
``blocks``, ``task_index``…) and writes ``action``; batched tensordicts (from
``SerialEnv``/``ParallelEnv``/collectors) are handled row by row.
"""

from __future__ import annotations

import logging

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bbrl import features
from bbrl import geometry as geo
from bbrl.assembly import Assembly, Physics
from bbrl.backend import PlacementNoise
from bbrl.env import blocks_from_params
from bbrl.geometry import Block
from bbrl.search import (
    ClosedLoopSnap,
    EngineCheck,
    Noise,
    PlanError,
    SearchResult,
    best_plan,
    nearest_candidate,
    reach_points,
    verify_plan,
)
from bbrl.tasks import Task, benchmark, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, EngineSettings

log = logging.getLogger(__name__)

#: How deep (block units) the beam planner covers targets when it can: 4 σ of the paper's placement noise.
REACH_MARGIN = 0.1
#: The placement noise the beam planner makes its plans robust to: the paper's (Table 1; bbrl.certify).
PLAN_NOISE = PlacementNoise(xz=0.025, theta_deg=1.0)
#: How far (|dx| + |dz|, block units) a drifted block may lie from its plan in the closed-loop noise check:
#: half the offset step (0.5), so the nearest candidate is still the planned placement on its drifted face.
SNAP_TOLERANCE = 0.25


class _RowPolicy(TensorDictModuleBase):
    """Base: apply :meth:`choose` to every row of a (possibly batched) tensordict."""

    in_keys: list = ["action_mask"]
    out_keys: list = ["action"]

    def choose(self, td: TensorDictBase) -> int:
        raise NotImplementedError

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims == 0:
            tensordict.set("action", torch.tensor(self.choose(tensordict), dtype=torch.int64))
            return tensordict
        flat = tensordict.reshape(-1)
        acts = torch.tensor([self.choose(flat[i]) for i in range(flat.shape[0])], dtype=torch.int64)
        tensordict.set("action", acts.reshape(tensordict.batch_size))
        return tensordict


def _feasible_indices(td: TensorDictBase) -> np.ndarray:
    idx = torch.nonzero(td.get("action_mask").reshape(-1)).reshape(-1).cpu().numpy()
    if len(idx) == 0:
        raise ValueError("no feasible placement in this state (action_mask is all False)")
    return idx


class RandomPolicy(_RowPolicy):
    """A uniformly random feasible placement (seeded)."""

    def __init__(self, seed: int | None = None) -> None:
        super().__init__()
        self._rng = np.random.default_rng(seed)

    def choose(self, td: TensorDictBase) -> int:
        return int(self._rng.choice(_feasible_indices(td)))


class GreedyPolicy(_RowPolicy):
    """The feasible placement with the largest immediate reward ``⟨φ(S, A), w(T)⟩`` (ties: lowest index)."""

    in_keys: list = ["action_mask", "candidates", "reward_field", "candidate_reach"]

    def choose(self, td: TensorDictBase) -> int:
        idx = torch.as_tensor(_feasible_indices(td))
        reach = td.get("candidate_reach", None)
        r = features.rewards(td.get("candidates")[idx], td.get("reward_field"),
                             reach[idx] if reach is not None else None)  # fmt: skip
        return int(idx[int(torch.argmax(r))])


class BeamPolicy(_RowPolicy):
    """Follow a beam-search plan (:func:`bbrl.search.best_plan`), adapting it to the observed blocks.

    The plan's next block is matched to the nearest feasible candidate of the observed state
    (within ``plan_tolerance`` block units and ``plan_angle_tolerance_deg``); the planner plans
    again from the observed state only when nothing matches. Plans are replayed in the
    rigid-body engine from the observed state (``engine``; ``None``: RBE alone decides), and
    one that stands after every placement is preferred. When no plan reaches the targets it
    logs a warning, records it in :attr:`no_plan_states` (task, blocks observed) and
    :attr:`no_plan`, and takes the placement with the best immediate reward.

    Args:
        tasks: The env's tasks, indexed by the observation's ``task_index``.
        physics: The model the planner plans with (the env's).
        width: The beam width of :func:`bbrl.search.best_plan`.
        plan_tolerance: The feasible candidate nearest to the plan's next block must lie this close to it
            (block units); otherwise the planner plans again from the observed state.
        plan_angle_tolerance_deg: ... and be turned by at most this much (modulo the shape's symmetry).
        engine: The rigid-body engine settings plans are checked with (:class:`bbrl.search.EngineCheck`).
        reach_margin: Plans cover every target with this margin (block units) when they can
            (:func:`bbrl.search.reach_points`): a target on a block's edge or corner is lost to the
            smallest placement error, and the closed loop then stacks block after block beside it.
        noise: The placement noise plans are made robust to (``None`` or ``noise_draws=0``: none). A plan
            that does not stand in ``noise_fraction`` of ``noise_draws`` closed-loop noisy replays in the
            engine from the observed state (each block commanded on the drifted structure as
            :meth:`choose` would, or a replan on the drifted structure: :class:`bbrl.search.ClosedLoopSnap`
            within :data:`SNAP_TOLERANCE`) is replaced by one at most a block longer that does, if the
            search finds one. From the empty assembly of a benchmark task where that search finds none,
            the task's stored solution (``known_plans``) is tried last: the beam does not find every
            robust plan (t11's counterweighted lever, stored by hand, is one it misses). Not first, and
            only one that covers its targets ``reach_margin`` deep: stored plans reach targets on edges
            and corners (t03, t07), which a drift uncovers; the check does not count that against them,
            and the loop then builds on beside the target (both failed so in the closed loop).
        known_plans: Stored plans by task name that may replace a plan from the empty assembly that is
            not robust to the noise (each must stand in the same closed-loop check, be a feasible
            solving sequence under ``physics`` (:func:`bbrl.search.verify_plan`) and cover every target
            ``reach_margin`` deep); they are used only on a task equal to the benchmark task of that
            name. ``None``: the benchmark's stored solutions (:func:`bbrl.tasks.load_known_solutions`);
            ``{}``: none.
    """

    # candidates and reward_field: for the greedy fallback when no plan reaches the targets
    in_keys: list = ["action_mask", "candidate_params", "blocks", "n_blocks", "task_index",
                     "candidates", "reward_field", "candidate_reach"]  # fmt: skip

    def __init__(
        self,
        tasks: list[Task],
        physics: Physics = Physics(),
        width: int = 128,
        plan_tolerance: float = 1e-4,
        plan_angle_tolerance_deg: float = 0.01,
        engine: EngineSettings | None = DEFAULT_SETTINGS,
        reach_margin: float = REACH_MARGIN,
        noise: Noise | None = PLAN_NOISE,
        noise_draws: int = 10,
        noise_fraction: float = 0.8,
        known_plans: dict[str, list[Block]] | None = None,
    ) -> None:
        super().__init__()
        self._known_plans = known_plans  # None: loaded when first needed
        self._benchmark: dict[str, Task] | None = None
        self.noise, self.noise_draws, self.noise_fraction = noise, int(noise_draws), float(noise_fraction)
        self.tasks = list(tasks)
        self.physics = physics
        self.width = int(width)
        self.plan_tolerance = float(plan_tolerance)
        self.plan_angle_tolerance_deg = float(plan_angle_tolerance_deg)
        self.engine = engine
        self.reach_margin = float(reach_margin)
        self._plans: dict[int, tuple[Block, ...]] = {}
        self._hopeless: set[int] = set()  # tasks whose last replan found no plan
        self._fragile: set[int] = set()  # tasks with no plan robust to the noise found in this episode
        self.replans = 0
        #: How often no plan reached the targets from an observed state (logged each time) ...
        self.no_plan = 0
        #: ... and where: (task name, number of observed blocks), in order.
        self.no_plan_states: list[tuple[str, int]] = []
        #: How often the first plan was not robust to the noise and a robust one replaced it ...
        self.robust_replans = 0
        #: ... and how often the plan taken falls in the engine even when placed exactly (logged each time).
        self.falling_plans = 0
        #: How often a stored plan replaced a plan from the empty assembly that was not robust to the noise.
        self.stored_plans = 0

    @property
    def uses_stored_plans(self) -> bool:
        """Whether a stored plan may be the last resort (``known_plans`` not ``{}``)."""
        return self._known_plans is None or bool(self._known_plans)

    def plan(self, task_index: int, state: Assembly, replan: bool = False) -> tuple[Block, ...]:
        """The plan for the task (a whole assembly); made from ``state`` when there is none yet or ``replan``.

        A plan is followed, not re-checked against the observed blocks: :meth:`choose` takes the
        feasible candidate nearest to the plan's next block, which after placement noise is that
        block placed against the observed structure, and plans again from the observed state only
        when no candidate lies within ``plan_tolerance`` of it (noise has drifted the structure too far)
        or the plan has run out without reaching the targets.
        """
        plan = self._plans.get(task_index)
        if replan or plan is None or len(plan) <= len(state):
            # after a failed replan in this episode, plan again cheaply: no deep reach, no wider beam
            # (t06, which has no plan, otherwise costs ~20 s per block)
            hopeless = task_index in self._hopeless and len(state) > 0
            r = best_plan(state.task, self.physics, width=self.width, start=state, engine=self.engine,
                          reach_margin=0.0 if hopeless else self.reach_margin,
                          max_width=self.width if hopeless else None)  # fmt: skip
            if r.solved and not hopeless:
                r = self._robust(task_index, state, r)
            self._hopeless.discard(task_index)
            if not r.solved:
                self._hopeless.add(task_index)
                log.warning(
                    "beam planner: no plan reaches the targets of %s from the observed state with %d blocks; "
                    "falling back to the best immediate reward", state.task.name, len(state),
                )  # fmt: skip
                self.no_plan += 1
                self.no_plan_states.append((state.task.name, len(state)))
                plan = state.blocks
            else:
                if r.stands is False:
                    log.warning("beam planner: the plan for %s from %d observed blocks falls in the engine "
                                "(no plan found stands)", state.task.name, len(state))  # fmt: skip
                    self.falling_plans += 1
                plan = r.blocks
            self._plans[task_index] = plan
            self.replans += 1
        return plan

    def _robust(self, task_index: int, state: Assembly, plan: SearchResult) -> SearchResult:
        """``plan``, or a plan at most one block longer that is robust to :attr:`noise` where ``plan`` is not.

        Robust: it stands in ``noise_fraction`` of ``noise_draws`` closed-loop noisy replays in the
        engine from ``state`` (:class:`bbrl.search.ClosedLoopSnap`). The search for a robust plan
        runs only when ``plan`` is not robust itself, and not again in an episode after a replan
        found none (on t04 and t11 each such search costs 10-30 s).
        """
        if self.noise is None or self.noise_draws <= 0 or self.engine is None:
            return plan
        if len(state) == 0:
            self._fragile.discard(task_index)
        elif task_index in self._fragile:
            return plan
        # a drifted structure whose next block lies farther than plan_tolerance from the plan makes the loop
        # plan again, and the new plan puts that block on the same face: up to SNAP_TOLERANCE counts as followed
        snap = ClosedLoopSnap(state.task, self.physics, max(self.plan_tolerance, SNAP_TOLERANCE),
                              max(self.plan_angle_tolerance_deg, 5.0))  # fmt: skip
        check = EngineCheck(self.engine, state.blocks, self.noise, self.noise_draws, self.noise_fraction, snap=snap)
        if check.stands(plan.blocks):
            return plan
        r = best_plan(state.task, self.physics, width=self.width, start=state, engine=self.engine,
                      reach_margin=self.reach_margin, max_width=self.width, noise=self.noise,
                      draws=self.noise_draws, min_fraction=self.noise_fraction, snap=snap,
                      max_blocks=min(len(plan.blocks) + 1, state.task.max_blocks))  # fmt: skip
        if r.solved and r.stands:
            self.robust_replans += 1
            return r
        # the last resort: the stored solution (its targets may lie on edges, which the searched plans avoid)
        stored = self._stored_plan(state) if len(state) == 0 else None
        if stored is not None and check.stands(stored.blocks):
            self.stored_plans += 1
            log.info("beam planner: the stored solution of %s (%d blocks) replaces the searched plan (%d blocks), "
                     "which is not robust to the placement noise, nor is any the search found one block longer",
                     state.task.name, len(stored.blocks), len(plan.blocks))  # fmt: skip
            return stored
        if len(state) > 0:
            self._fragile.add(task_index)
        return plan

    def _stored_plan(self, state: Assembly) -> SearchResult | None:
        """The stored plan of ``state``'s task from the empty assembly, verified under :attr:`physics`; or None."""
        if self._known_plans is None:
            self._known_plans = load_known_solutions()
        blocks = self._known_plans.get(state.task.name)
        if not blocks:
            return None
        if self._benchmark is None:
            self._benchmark = {t.name: t for t in benchmark()}
        if self._benchmark.get(state.task.name) != state.task:  # a task of the same name, built differently
            return None
        try:
            r = verify_plan(state.task, list(blocks), self.physics, self.engine)
        except PlanError:
            return None
        # as deep as the planner's own plans reach: a target on an edge or a corner is lost to drift (t03, t07)
        points = reach_points(state.task.target_array, self.reach_margin)
        polygons = np.stack([b.polygon for b in r.blocks])
        deep = geo.point_polygon_distance(points.reshape(-1, 2), polygons).min(0) <= geo.EXACT_TOL
        return r if bool(deep.all()) else None

    def choose(self, td: TensorDictBase) -> int:
        idx = _feasible_indices(td)
        t = int(td.get("task_index").reshape(-1)[0])
        n = int(td.get("n_blocks").reshape(-1)[0])
        state = Assembly(self.tasks[t], blocks_from_params(td.get("blocks"), n))
        params = td.get("candidate_params")[torch.as_tensor(idx)].cpu().numpy()
        for attempt in range(2):
            plan = self.plan(t, state, replan=attempt == 1)
            if len(plan) <= n:  # no plan reaches the targets (logged in plan()): the best immediate reward
                return GreedyPolicy().choose(td)
            best, dist, turn = nearest_candidate(params, plan[n])
            if (dist <= max(self.plan_tolerance, 1e-6) and turn <= self.plan_angle_tolerance_deg) or attempt == 1:
                return int(idx[best])
        raise AssertionError("unreachable")
