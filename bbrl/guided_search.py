"""Beam search guided by the learned Q: exploration that looks further than one rollout (``agent.guided_width``).

An ε-greedy rollout follows one path; a task whose solution needs a few blocks that the learned
Q does not yet rank first (a span's second pillar) is found only by luck. This search keeps
``width`` partial structures per depth instead of one. Each child ``(S_t, A)`` of a beam state is
scored by what the learner believes it is worth from the start,

    score = Σ_{k<t} γ^k r_k  +  γ^t Q(S_t, A),      Q = ⟨Ψθ(S_t, A, T), w(T)⟩,

the exact discounted reward of the path so far plus the learned value of the step (Ψθ's residual
φ(S, A) makes the step's own reward, reach bonus included, exact). The ``width`` best children
(distinct sets of placed polygons) become the next beam; the first depth at which a child reaches
every target ends the search with the best-scored such child (the fewest blocks found). No
hand-made heuristic and no stored solution enter: only the env's rules (feasible placements, the
reward, the success test) and the learner's Q — the issue's "search guided by the learned Q during
rollouts", not a planner's demonstration.

``python -m bbrl.guided_search POLICY --width 8 [--tasks t09_arch …] [overrides]`` runs the search
with a trained policy on the config's tasks and prints, per task, whether it solved it, its blocks, its
score, the candidates evaluated and the seconds (the README's offline measurements).

Each depth costs one batched U-Net call per beam state (over its feasible candidates) and one
feasible-set enumeration per kept child. The training loop (:mod:`bbrl.train`) replays the
returned plan through the env with :class:`bbrl.demonstration.PlanPolicy` and stores it as
off-policy data (one-step windows: the search, not the greedy policy, chose the actions).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from bbrl import features
from bbrl.assembly import Assembly, Physics
from bbrl.features import FeatureSpec
from bbrl.geometry import Block
from bbrl.nets import SuccessorFeatures
from bbrl.policy import q_values, successor_features
from bbrl.search import state_key
from bbrl.tasks import Task


@dataclass(frozen=True)
class GuidedResult:
    """The search's plan: its blocks, whether they solve the task, its score, and the U-Net candidates evaluated."""

    blocks: tuple[Block, ...]
    solved: bool
    score: float
    evaluated: int


@dataclass(frozen=True)
class _Node:
    assembly: Assembly
    state_image: np.ndarray  # ψ(S), (d, d)
    ret: float  # Σ_{k<t} γ^k r_k


def guided_beam(net: SuccessorFeatures, task: Task, physics: Physics, spec: FeatureSpec, width: int,
                gamma: float, chunk: int = 256) -> GuidedResult:  # fmt: skip
    """Beam search of ``width`` on ``task`` from the empty assembly, children scored by the learned Q.

    Returns the first solving plan found (fewest blocks; best score among them), or else the best-scored
    state of the last depth reached (the task's budget, or the depth before every beam state was a dead end).
    """
    if width < 1:
        raise ValueError(f"the guided search needs a beam width >= 1, got {width}")
    device = next(net.parameters()).device
    task_img = torch.from_numpy(features.task_image(task, spec)).to(device)
    field = torch.from_numpy(features.reward_field(task, spec)).to(device)
    field_np = field.cpu().numpy()
    empty = Assembly(task)
    beam = [_Node(empty, features.state_image(empty.polygons, spec), 0.0)]
    last: tuple[float, tuple[Block, ...]] = (-np.inf, ())
    evaluated = 0
    for depth in range(task.max_blocks):
        discount = gamma**depth
        # every child of every beam state: (score, parent, candidate), with what its selection needs
        scored: list[tuple[float, int, int]] = []
        expanded: list[
            tuple[object, np.ndarray, np.ndarray, np.ndarray]
        ] = []  # per parent: candidates, images, r, solves
        for n_i, node in enumerate(beam):
            cands = node.assembly.feasible(physics).candidates
            polys = cands.polygon
            if len(polys) == 0:
                expanded.append((cands, np.zeros(0), np.zeros(0), np.zeros(0, bool)))
                continue
            imgs = features.rasterize(polys, spec)
            # the env's rule (a beam state has a missing target)
            ends, reach = node.assembly.candidate_ends_and_reach(polys)
            solves = reach == int((~node.assembly.reached()).sum())
            expanded.append((cands, imgs, features.rewards(imgs, field_np, reach), solves))
            with torch.no_grad():
                psi = successor_features(net, torch.from_numpy(node.state_image).to(device), task_img,
                                         torch.from_numpy(imgs).to(device), chunk, torch.from_numpy(ends).to(device),
                                         torch.from_numpy(reach).to(device))  # fmt: skip
                q = q_values(psi, field).cpu().numpy()
            evaluated += len(q)
            scored.extend((node.ret + discount * float(q[i]), n_i, i) for i in range(len(q)))
        if not scored:
            break  # no feasible placement left in any beam state: a dead end
        scored.sort(key=lambda s: (-s[0], s[1], s[2]))  # best first; ties keep enumeration order
        children: list[tuple[float, _Node]] = []
        solving: list[tuple[float, tuple[Block, ...]]] = []
        seen: set[frozenset] = set()
        for score, n_i, i in scored:
            cands, imgs, r, solves = expanded[n_i]
            if len(children) >= width and not solves[i]:
                continue
            node = beam[n_i]
            block = cands.placement(i).block  # type: ignore[attr-defined]
            blocks = (*node.assembly.blocks, block)
            key = state_key(blocks)
            if key in seen:
                continue
            seen.add(key)
            if solves[i]:
                solving.append((score, blocks))
            elif len(children) < width:
                child = _Node(node.assembly.add(block), node.state_image + imgs[i], node.ret + discount * float(r[i]))
                children.append((score, child))
        if solving:
            score, blocks = max(solving, key=lambda s: s[0])
            return GuidedResult(blocks, True, score, evaluated)
        if not children:
            break
        last = (children[0][0], children[0][1].assembly.blocks)
        beam = [c for _, c in children]
    return GuidedResult(last[1], False, float(last[0]), evaluated)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bbrl.guided_search", description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", type=Path, help="policy.pt, a training checkpoint, or a run directory")
    parser.add_argument("--width", type=int, default=8, help="beam width (agent.guided_width)")
    parser.add_argument("--tasks", nargs="*", default=None, help="task names (default: every task of the config)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/config.yaml")
    args = parser.parse_args(argv)
    from hydra import compose, initialize_config_dir

    from bbrl import config
    from bbrl.policy import load_policy

    config.register()
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=list(args.overrides))
    env = config.env_from(cfg)
    try:
        net = load_policy(args.policy, feature_spec=env.feature_spec).net
    except (FileNotFoundError, ValueError) as e:
        print(f"python -m bbrl.guided_search: {e}", file=sys.stderr)
        return 2
    names = [t.name for t in env.tasks]
    unknown = [n for n in args.tasks or [] if n not in names]
    if unknown:
        print(f"python -m bbrl.guided_search: no task {unknown[0]!r} in this config (tasks: {', '.join(names)})",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        solved = 0
        for task in env.tasks:
            if args.tasks and task.name not in args.tasks:
                continue
            t0 = time.perf_counter()
            r = guided_beam(net, task, env.physics, env.feature_spec, args.width, float(cfg.agent.gamma))
            solved += r.solved
            print(f"{task.name:20s} solved {r.solved!s:5s} blocks {len(r.blocks):2d} score {r.score:8.3f} "
                  f"evaluated {r.evaluated:6d} {time.perf_counter() - t0:6.1f} s")  # fmt: skip
        print(f"solved {solved} of {len(args.tasks or names)} at width {args.width}")
    except ValueError as e:
        print(f"python -m bbrl.guided_search: {e}", file=sys.stderr)
        return 2
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
