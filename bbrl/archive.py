"""The best trajectories found per task, and rollouts restarted from their prefixes (``agent.restarts``).

An exploration aid in the spirit of Go-Explore (Ecoffet et al., 2021: "first return, then explore"):
ε-greedy rollouts from the empty assembly rarely get deep into the long tasks (an 8-block arch
needs eight good choices in a row), so a task the last greedy pass did not solve also gets
rollouts that first *return* to a state of one of its best trajectories so far, by replaying
that trajectory's first ``k`` actions, and then *explore* from there with the acting policy.

This is exact here, as hindsight relabelling is: the simulated world is deterministic, so
replaying the same candidate indices from the empty assembly reaches the same state (checked:
each replayed action must place the block the archived one placed; a mismatch ends the replay
there). Only the explored part of a restarted rollout is stored as on-policy data; the replayed
prefix is already in the replay buffer from the rollout that found it. Nothing here reads the
planners or the stored solutions: every trajectory in the archive was built by the learner's own
rollouts (exploring, restarted or greedy).

The archive is bookkeeping (no env); :class:`PrefixPolicy` wraps the acting policy for one restarted
rollout, and the training loop (:mod:`bbrl.train`) runs the episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

#: a placed block as the archive keeps it: (shape, x, z, θ) rounded, to check a replay
Placement = tuple[str, float, float, float]


def placement_key(shape: str, x: float, z: float, theta: float) -> Placement:
    """The archive's key of a placed block (rounded to 1e-6 so that a replay compares equal)."""
    return (str(shape), round(float(x), 6), round(float(z), 6), round(float(theta), 6))


@dataclass(frozen=True)
class Trajectory:
    """One episode of a task: its actions (candidate indices), the blocks they placed, its discounted return."""

    actions: tuple[int, ...]
    placements: tuple[Placement, ...]
    score: float
    solved: bool

    def __post_init__(self) -> None:
        if len(self.actions) != len(self.placements):
            raise ValueError(f"a trajectory needs one placement per action, got {len(self.actions)} actions "
                             f"and {len(self.placements)} placements")  # fmt: skip


class EpisodeArchive:
    """Per task, the ``keep`` best distinct trajectories by discounted return; prefixes to restart from.

    Args:
        n_tasks: Number of tasks (indexed 0 .. n_tasks - 1).
        keep: How many distinct trajectories to keep per task (ranked by discounted return).
        seed: Seed of the draws of :meth:`prefix`.
    """

    def __init__(self, n_tasks: int, keep: int, seed: int) -> None:
        if n_tasks < 1:
            raise ValueError(f"an archive needs at least one task, got {n_tasks}")
        if keep < 1:
            raise ValueError(f"agent.restart_keep must be >= 1 trajectory per task, got {keep}")
        self.keep = int(keep)
        self.best: list[list[Trajectory]] = [[] for _ in range(n_tasks)]
        self.rng = np.random.default_rng(seed)

    def add(self, task_index: int, trajectory: Trajectory) -> bool:
        """Offer a trajectory; returns whether it is now among the task's ``keep`` best (duplicates are not)."""
        if not trajectory.actions:
            return False
        kept = self.best[task_index]
        if any(t.placements == trajectory.placements for t in kept):
            return False
        if len(kept) >= self.keep and trajectory.score <= kept[-1].score:
            return False
        kept.append(trajectory)
        kept.sort(key=lambda t: -t.score)
        del kept[self.keep :]
        return trajectory in kept

    def prefix(self, task_index: int) -> Trajectory | None:
        """A restart point: one of the task's kept trajectories (uniformly), cut after ``k`` of its actions.

        ``k`` is uniform in 1 .. n - 1 for a trajectory of n actions, so at least one choice is left to
        explore. ``None`` when the task has no trajectory of two or more actions.
        """
        kept = [t for t in self.best[task_index] if len(t.actions) >= 2]
        if not kept:
            return None
        t = kept[int(self.rng.integers(len(kept)))]
        k = int(self.rng.integers(1, len(t.actions)))
        return Trajectory(t.actions[:k], t.placements[:k], t.score, t.solved)

    def state_dict(self) -> dict[str, Any]:
        return {
            "keep": self.keep,
            "best": [
                [(list(t.actions), [list(p) for p in t.placements], t.score, t.solved) for t in kept]
                for kept in self.best
            ],  # fmt: skip
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if len(state["best"]) != len(self.best):
            raise ValueError(f"the archive holds {len(state['best'])} tasks, this run has {len(self.best)}")
        self.keep = int(state["keep"])
        self.best = [[Trajectory(tuple(int(a) for a in acts), tuple(placement_key(*p) for p in pls), float(s), bool(v))
                      for acts, pls, s, v in kept] for kept in state["best"]]  # fmt: skip
        self.rng.bit_generator.state = state["rng"]


class PrefixPolicy:
    """Replays a trajectory's actions, then hands over to ``policy``.

    A replayed step does not call ``policy`` (its Q values are not needed: the prefix is not stored as
    on-policy data again, and a relabelled copy bootstraps one step): it writes the acting policy's
    keys with ``greedy_action = -1`` (no greedy choice computed, so the step counts as exploratory) and
    NaN action values. ``placement_of(td, action)`` gives the block a candidate places, to check the
    replay. ``replayed`` counts the actions replayed so far (less than the prefix when a placement did
    not match: then ``policy`` takes over from that step).
    """

    def __init__(self, policy: Callable[[TensorDictBase], TensorDictBase], prefix: Trajectory,
                 placement_of: Callable[[TensorDictBase, int], Placement]) -> None:  # fmt: skip
        self.policy = policy
        self.prefix = prefix
        self.placement_of = placement_of
        self.replayed = 0
        self._broken = False

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        t = self.replayed
        if self._broken or t >= len(self.prefix.actions):
            return self.policy(td)
        action = self.prefix.actions[t]
        mask = td["action_mask"]
        if action >= len(mask) or not bool(mask[action]) or self.placement_of(td, action) != self.prefix.placements[t]:
            self._broken = True  # the world did not repeat itself: the policy goes on from here
            return self.policy(td)
        td.set("action", torch.tensor(action, dtype=torch.int64))
        td.set("greedy_action", torch.tensor(-1, dtype=torch.int64))
        td.set("action_value", torch.full(mask.shape, float("nan")))
        td.set("chosen_action_value", torch.full((1,), float("nan")))
        self.replayed += 1
        return td


def trajectory_of(actions: Sequence[int], placements: Sequence[Placement], score: float,
                  solved: bool) -> Trajectory:  # fmt: skip
    """A :class:`Trajectory` from an episode's actions and placed blocks."""
    return Trajectory(tuple(int(a) for a in actions), tuple(placements), float(score), bool(solved))
