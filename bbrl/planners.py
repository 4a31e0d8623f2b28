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
from bbrl.assembly import Assembly, Physics
from bbrl.env import blocks_from_params
from bbrl.geometry import SHAPE_NAMES, SHAPES, Block
from bbrl.search import best_plan
from bbrl.tasks import Task
from bbrl.world import DEFAULT_SETTINGS, EngineSettings

log = logging.getLogger(__name__)

#: How deep (block units) the beam planner covers targets when it can: 4 σ of the paper's placement noise.
REACH_MARGIN = 0.1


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
    ) -> None:
        super().__init__()
        self.tasks = list(tasks)
        self.physics = physics
        self.width = int(width)
        self.plan_tolerance = float(plan_tolerance)
        self.plan_angle_tolerance_deg = float(plan_angle_tolerance_deg)
        self.engine = engine
        self.reach_margin = float(reach_margin)
        self._plans: dict[int, tuple[Block, ...]] = {}
        self._hopeless: set[int] = set()  # tasks whose last replan found no plan
        self.replans = 0
        #: How often no plan reached the targets from an observed state (logged each time) ...
        self.no_plan = 0
        #: ... and where: (task name, number of observed blocks), in order.
        self.no_plan_states: list[tuple[str, int]] = []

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
                plan = r.blocks
            self._plans[task_index] = plan
            self.replans += 1
        return plan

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
            best, dist = _nearest(params, plan[n])
            sym = SHAPES[plan[n].shape].symmetry_deg  # a square turned by 90 degrees is the same block
            turn = abs(((params[best, 3] - plan[n].pose.theta + sym / 2) % sym) - sym / 2)
            if (dist <= max(self.plan_tolerance, 1e-6) and turn <= self.plan_angle_tolerance_deg) or attempt == 1:
                return int(idx[best])
        raise AssertionError("unreachable")


def _nearest(params: np.ndarray, block: Block) -> tuple[int, float]:
    """Index of the candidate row ``(shape, x, z, theta)`` closest to ``block``, and its position distance."""
    same = params[:, 0] == SHAPE_NAMES.index(block.shape)
    d = np.abs(params[:, 1] - block.pose.x) + np.abs(params[:, 2] - block.pose.z)
    d_theta = np.abs(((params[:, 3] - block.pose.theta + 180.0) % 360.0) - 180.0) / 360.0
    d = np.where(same, d, np.inf)
    best = int(np.argmin(d + d_theta))
    if not np.isfinite(d[best]):
        return 0, float("inf")
    return best, float(d[best])
