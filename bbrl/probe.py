"""Probe a learned policy along each task's stored solution: does its Q know the way?

For every step of a benchmark solution (``conf/tasks/benchmark/known_solutions.json``),
placed exactly from the empty assembly in the env, this reports:

* the rank of the solution's next block among the feasible candidates under the learned
  ``Q = ⟨Ψθ, w⟩`` (0: the greedy policy would place it);
* ``Q(sol)``, the learned value of that block, against ``G``, the discounted return the
  solution actually earns from there (``Σ_k γ^k r_k``, the env's rewards): ``G − Q(sol)`` is
  how much the network underestimates the path it should take;
* ``Q(argmax)``, the value of the block the greedy policy prefers instead.

A solution the greedy policy keeps has rank 0 at every step; where the rank is not 0 and
``Q(argmax) > Q(sol)`` although ``G`` is larger, the learner has not (yet) carried the
solution's value back to that step.

``python -m bbrl.probe POLICY [--tasks t04_bridge t09_arch] [OVERRIDE ...]``: ``POLICY`` is a
``policy.pt``, a training checkpoint or a run directory (:func:`bbrl.policy.load_policy`);
the env comes from the training config with the Hydra overrides.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from bbrl.env import AssemblyEnv, block_params
from bbrl.geometry import Block
from bbrl.policy import SuccessorFeaturePolicy


@dataclass(frozen=True)
class ProbeStep:
    """One step along the solution."""

    step: int
    n_candidates: int
    rank: int  # of the solution's block under the learned Q (0: greedy takes it)
    q_solution: float
    q_argmax: float
    ret: float  # G: the discounted return the solution earns from this step on


def _candidate_of(td: TensorDict, block: Block) -> int:
    """Index of the feasible candidate that places ``block`` (a clear error when none does)."""
    n = int(td["action_mask"].sum())
    params = td["candidate_params"][:n].numpy()
    want = block_params([block])[0]
    dtheta = np.abs((params[:, 3] - want[3] + 180.0) % 360.0 - 180.0)
    err = np.abs(params[:, 1] - want[1]) + np.abs(params[:, 2] - want[2]) + dtheta / 90.0
    err[params[:, 0] != want[0]] = np.inf
    k = int(np.argmin(err))
    if not err[k] < 1e-6:
        raise ValueError(f"the solution's block {block} is not among the {n} feasible candidates of this state")
    return k


def probe(env: AssemblyEnv, policy: SuccessorFeaturePolicy, task_index: int, solution: list[Block],
          gamma: float) -> tuple[list[ProbeStep], bool]:  # fmt: skip
    """Walk ``solution`` on ``env``'s task ``task_index``; returns the steps and whether it solved the task."""
    eps, policy.epsilon = policy.epsilon, 0.0
    try:
        td = env.reset(TensorDict({"task_index": torch.tensor(task_index)}, []))
        rows: list[tuple[int, int, int, float, float]] = []
        rewards: list[float] = []
        solved = False
        for t, block in enumerate(solution):
            policy(td)
            n = int(td["action_mask"].sum())
            k = _candidate_of(td, block)
            q = td["action_value"][:n]
            rank = int((q > q[k]).sum())
            rows.append((t, n, rank, float(q[k]), float(q.max())))
            td["action"] = torch.tensor(k)
            td = env.step(td)
            rewards.append(float(td["next", "reward"]))
            if bool(td["next", "done"]):
                solved = int(td["next", "outcome"]) == 1
                break
            td = td["next"].clone()
    finally:
        policy.epsilon = eps
    returns = [sum(gamma**j * r for j, r in enumerate(rewards[i:])) for i in range(len(rewards))]
    steps = [ProbeStep(t, n, rank, qs, qa, g) for (t, n, rank, qs, qa), g in zip(rows, returns, strict=True)]
    return steps, solved


def table(name: str, steps: list[ProbeStep], solved: bool) -> str:
    kept = all(s.rank == 0 for s in steps)
    lines = [f"{name}: {len(steps)} steps, {'solved' if solved else 'NOT solved'} by the stored plan; "
             f"greedy {'keeps' if kept else 'leaves'} it"]  # fmt: skip
    for s in steps:
        lines.append(f"  step {s.step:2d}: rank {s.rank:3d} of {s.n_candidates:3d}   Q(sol) {s.q_solution:7.2f}   "
                     f"G {s.ret:7.2f}   Q(argmax) {s.q_argmax:7.2f}")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bbrl.probe", description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", type=Path, help="policy.pt, a training checkpoint, or a run directory")
    parser.add_argument("--tasks", nargs="*", default=None, help="task names (default: every task of the config)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/config.yaml")
    args = parser.parse_args(argv)
    from hydra import compose, initialize_config_dir

    from bbrl import config
    from bbrl.policy import load_policy
    from bbrl.tasks import load_known_solutions

    config.register()
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=list(args.overrides))
    env = config.env_from(cfg)
    try:
        policy = load_policy(args.policy, feature_spec=env.feature_spec)
    except (FileNotFoundError, ValueError) as e:
        print(f"python -m bbrl.probe: {e}", file=sys.stderr)
        return 2
    solutions = load_known_solutions()
    names = [t.name for t in env.tasks]
    for name in args.tasks or names:
        if name not in names:
            print(f"python -m bbrl.probe: no task {name!r} in this config (tasks: {', '.join(names)})", file=sys.stderr)
            return 2
        if name not in solutions:
            print(f"{name}: no stored solution")
            continue
        steps, solved = probe(env, policy, names.index(name), solutions[name], float(cfg.agent.gamma))
        print(table(name, steps, solved))
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
