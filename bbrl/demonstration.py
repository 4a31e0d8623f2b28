"""Stored solutions as demonstrations (``agent.demo_episodes``): a labelled variant, off by default.

Issue 10 allows planner solutions in the replay buffer only as a separate variant that is off by
default and reported on its own line. With ``agent.demo_episodes=N`` each of the first ``N``
training episodes also runs, on every task with a stored solution
(``conf/tasks/benchmark/known_solutions.json``, made by :mod:`bbrl.search`), that solution through
the env and stores its transitions. Its purpose is a diagnostic: whether the learner, with each
task's solution in its buffer, values and follows it (then exploration is what the default lacks)
or not (then the fit is).

A demonstration is off-policy data: its actions are the planner's, not the learner's greedy
choices, so :class:`PlanPolicy` writes ``greedy_action = -1`` and the buffer stores it with
one-step windows (``on_policy=False``, as a relabelled episode: :func:`bbrl.replay.compact`).
The records call its rows ``demo``; the solved-task curve still comes from the greedy pass only.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from bbrl.assembly import Physics
from bbrl.geometry import Block
from bbrl.search import PlanError, nearest_candidate, verify_plan
from bbrl.tasks import Task, benchmark, load_known_solutions
from bbrl.world import EngineSettings

#: How far (|dx| + |dz|, block units; degrees) the plan's block may lie from the candidate it is taken for.
MATCH_TOLERANCE = 1e-6
MATCH_ANGLE_DEG = 0.01


Plans = dict[int, tuple[Block, ...]]


def demonstration_plans(tasks: list[Task], physics: Physics, engine: EngineSettings | None,
                        plans: dict[str, list[Block]] | None = None) -> tuple[Plans, list[str]]:  # fmt: skip
    """The stored solution of each task that has one: task index → its blocks; and the names of the tasks left out.

    A task gets its stored plan only when it equals the benchmark task of its name (a transformed or
    user task of the same name does not), the plan is a feasible solving sequence under ``physics``
    and, with ``engine``, stands in the engine after every placement (:func:`bbrl.search.verify_plan`).
    ``plans``: by task name (default: the benchmark's stored solutions).
    """
    known = load_known_solutions() if plans is None else plans
    bench = {t.name: t for t in benchmark()}
    out: Plans = {}
    left_out: list[str] = []
    for i, task in enumerate(tasks):
        blocks = known.get(task.name)
        if not blocks or bench.get(task.name) != task:
            left_out.append(task.name)
            continue
        try:
            r = verify_plan(task, list(blocks), physics, engine)
        except PlanError:
            left_out.append(task.name)
            continue
        if r.stands is False:
            left_out.append(task.name)
            continue
        out[i] = r.blocks
    return out, left_out


class PlanPolicy:
    """Places the next block of the task's plan: the feasible candidate at its pose (``greedy_action = -1``).

    Raises :class:`bbrl.search.PlanError` when the plan's next block is not a feasible candidate of
    the state (the env is not the one the plan was verified in), or the plan has no block left.
    """

    def __init__(self, plans: Plans) -> None:
        self.plans = plans

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        t = int(td["task_index"].reshape(-1)[0])
        n = int(td["n_blocks"].reshape(-1)[0])
        plan = self.plans[t]
        if n >= len(plan):
            raise PlanError(f"task {t}: the plan has {len(plan)} blocks and the state already has {n}")
        mask = td["action_mask"]
        idx = torch.nonzero(mask).reshape(-1)
        if len(idx) == 0:
            raise PlanError(f"task {t}: block {n} of the plan, but the state has no feasible placement")
        params = td["candidate_params"][idx].cpu().numpy()
        best, dist, turn = nearest_candidate(params, plan[n])
        if dist > MATCH_TOLERANCE or turn > MATCH_ANGLE_DEG:
            raise PlanError(f"task {t}: block {n} of the plan ({plan[n].shape} at {plan[n].pose}) is not a feasible "
                            f"candidate: the nearest lies {dist:.3g} away, turned by {turn:.3g} degrees")  # fmt: skip
        td.set("action", torch.tensor(int(idx[best]), dtype=torch.int64))
        td.set("greedy_action", torch.tensor(-1, dtype=torch.int64))
        td.set("action_value", torch.full(mask.shape, float("nan")))
        td.set("chosen_action_value", torch.full((1,), float("nan")))
        return td
