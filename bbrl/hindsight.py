"""Hindsight relabelling: a failed episode, told again as the solution of the task it did solve.

An episode that ran out of blocks (or into a dead end, or a collapse) still built something.
Whether a placement is feasible never depends on the targets (only on the blocks, the
obstacles and the space), so the same placements, in the same states, are an exact episode
of another task ``T'``: the same obstacles, with targets at points the structure reached.
That episode ends as *solved* at the first step at which every new target is reached; the
steps after it are dropped. Successor features are conditioned on the task images
(ξ(T'), w(T')), so what the network learns on ``T'`` — how to reach a point — carries over to
the benchmark tasks whose targets it has not reached yet (Andrychowicz et al., 2017, for the
idea; the task here is the goal).

The new targets are the top points of the highest placed blocks (the midpoint of each
block's most upward-facing edge, on its boundary, so the block reaches it), one per target of
the original task, from distinct blocks: the "final"-style choice, the farthest the episode
got. Everything the replay stores is recomputed for ``T'`` exactly: which candidates reach a
new target (``candidate_reach``), which end the episode (``candidate_ends``), the reward and
the done flags. Pure numpy and tensordict; the images of the states and actions are reused.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
from tensordict import TensorDictBase

from bbrl import features
from bbrl import geometry as geo
from bbrl.env import SOLVED, blocks_from_params
from bbrl.features import FeatureSpec
from bbrl.tasks import Task


def top_point(polygon: np.ndarray) -> np.ndarray:
    """Midpoint of the polygon's most upward-facing edge ``(2,)`` (counter-clockwise vertices ``(v, 2)``)."""
    f = geo.faces(polygon[None])
    i = int(np.argmax(f.normal[0, :, 1]))
    return 0.5 * (f.start[0, i] + f.end[0, i])


def hindsight_targets(polygons: np.ndarray, n_targets: int) -> np.ndarray | None:
    """Targets ``(n, 2)``: the top points of the ``n`` highest blocks (by that point), or None if too few blocks."""
    if len(polygons) < n_targets or n_targets < 1:
        return None
    tops = np.stack([top_point(p) for p in polygons])
    order = np.lexsort((np.arange(len(tops)), -tops[:, 1]))  # highest first, then earliest
    return tops[order[:n_targets]]


def _polygons(params: torch.Tensor) -> np.ndarray:
    blocks = blocks_from_params(params, len(params))
    return np.stack([b.polygon for b in blocks]) if blocks else np.zeros((0, 4, 2))


def _reach_and_ends(td: TensorDictBase, task: Task) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    """``candidate_reach``, ``candidate_ends`` of an observation for ``task``, and which of its targets are reached."""
    k = td["action_mask"].shape[-1]
    n_c = int(td["action_mask"].sum())
    n_b = int(td["n_blocks"].reshape(-1)[0])
    targets = task.target_array
    placed = _polygons(td["blocks"][:n_b])
    reached = geo.contains_points(placed, targets).any(0) if n_b else np.zeros(len(targets), bool)
    reach = torch.zeros(k, dtype=torch.int64)
    ends = torch.zeros(k, dtype=torch.bool)
    if n_c:
        missing = targets[~reached]
        cands = _polygons(td["candidate_params"][:n_c])
        if len(missing):
            inside = geo.contains_points(cands, missing)
            reach[:n_c] = torch.from_numpy(inside.sum(1).astype(np.int64))
            ends[:n_c] = torch.from_numpy(inside.all(1) | (n_b + 1 >= task.max_blocks))
        else:
            ends[:n_c] = True
    return reach, ends, reached


def relabel(
    task: Task, transitions: list[TensorDictBase], spec: FeatureSpec, task_index: int
) -> tuple[Task, list[TensorDictBase]] | None:
    """The episode ``transitions`` (env tensordicts, root and ``next``) retold as a solved episode of a new task.

    Returns ``(T', transitions')`` with ``task_index`` set to ``task_index`` (the slot of ``T'`` in
    the replay's task table), or None when the episode cannot be relabelled (it solved its task,
    was aborted, or placed fewer blocks than the task has targets).
    """
    if not transitions:
        return None
    last = transitions[-1]["next"]
    if int(last["outcome"]) == SOLVED:
        return None
    n_final = int(last["n_blocks"].reshape(-1)[0])
    final = _polygons(last["blocks"][:n_final])
    targets = hindsight_targets(final, len(task.targets))
    if targets is None:
        return None
    new = replace(task, name=f"{task.name}~hindsight", targets=tuple((float(x), float(z)) for x, z in targets))
    field = features.reward_field(new, spec)
    out: list[TensorDictBase] = []
    for td in transitions:
        td = td.clone()
        reach, ends, _ = _reach_and_ends(td, new)
        td["candidate_reach"], td["candidate_ends"] = reach, ends
        td["task_index"] = torch.tensor([task_index])
        nxt = td["next"]
        n_reach, n_ends, reached = _reach_and_ends(nxt, new)
        nxt["candidate_reach"], nxt["candidate_ends"] = n_reach, n_ends
        nxt["task_index"] = torch.tensor([task_index])
        a = int(td["action"])
        img = td["candidates"][a][None].numpy()
        nxt["reward"] = torch.tensor(
            [float(features.rewards(img, field, [int(reach[a])])[0])], dtype=torch.float32
        )  # the commanded block's reward under T' (the env's is the executed block's; equal when exact)
        nxt["targets_reached"] = torch.tensor([int(reached.sum())])
        solved = bool(reached.all())
        nxt["done"] = torch.tensor([solved or bool(nxt["done"])])
        nxt["terminated"] = torch.tensor([solved or bool(nxt["terminated"])])
        if solved:
            nxt["outcome"] = torch.tensor([SOLVED])
            nxt["truncated"] = torch.tensor([False])
        out.append(td)
        if solved:
            break
    return new, out
