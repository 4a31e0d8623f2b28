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

**Retention** (``--retain K [--copies N]``, a training checkpoint only): does the learner keep a
solution it has seen? The run's learner is restored (network, target, optimiser, replay), the
task's stored plan is run once in the env as an exploring rollout would have been (each action
marked as not the greedy one where it is not) and stored ``N`` times, then ``K`` policy
iterations of the run's own update (:func:`bbrl.train.update`) follow, with the probe after each:
a learner that retains what it saw brings ``G − Q(sol)`` to about 0 and every rank to 0.
``--agent KEY=VALUE`` (``--buffer KEY=VALUE``) changes a setting of the run's ``agent`` (``buffer``)
config for those updates (a loss variant, ``target_eval``, prioritised draws); settings the
checkpoint predates take today's defaults.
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
    reach_solution: float = 0.0  # the part of Q(sol) from Ψ's reach channel (B x the discounted targets it expects)
    reach_ret: float = 0.0  # the part of G from reaching targets (B x the discounted targets the plan reaches)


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
        rows: list[tuple[int, int, int, float, float, float]] = []
        rewards: list[float] = []
        bonuses: list[float] = []
        solved = False
        bonus = float(env.feature_spec.reach_bonus)
        for t, block in enumerate(solution):
            policy(td)
            n = int(td["action_mask"].sum())
            k = _candidate_of(td, block)
            q = td["action_value"][:n]
            rank = int((q > q[k]).sum())
            with torch.no_grad():  # the reach channel's share of Q(sol): B x Σ Ψ_reach / (pixels per block area)
                psi = policy.net(
                    td["state"][None].float(),
                    td["candidates"][k][None],
                    td["task"][None],
                    td["candidate_ends"][k].reshape(1),
                    td["candidate_reach"][k].reshape(1).float(),
                )
            reach_q = bonus * float(psi[0, 1].sum()) / env.feature_spec.pixels_per_unit_area
            rows.append((t, n, rank, float(q[k]), float(q.max()), reach_q))
            td["action"] = torch.tensor(k)
            td = env.step(td)
            rewards.append(float(td["next", "reward"]))
            bonuses.append(bonus * float(td["candidate_reach"][k]))
            if bool(td["next", "done"]):
                solved = int(td["next", "outcome"]) == 1
                break
            td = td["next"].clone()
    finally:
        policy.epsilon = eps
    returns = [sum(gamma**j * r for j, r in enumerate(rewards[i:])) for i in range(len(rewards))]
    reach = [sum(gamma**j * r for j, r in enumerate(bonuses[i:])) for i in range(len(bonuses))]
    steps = [ProbeStep(t, n, rank, qs, qa, g, rq, rg)
             for (t, n, rank, qs, qa, rq), g, rg in zip(rows, returns, reach, strict=True)]  # fmt: skip
    return steps, solved


class _Scripted:
    """Plays a stored plan through ``policy`` (which still writes its greedy choice and Q values)."""

    def __init__(self, policy: SuccessorFeaturePolicy, plan: list[Block]) -> None:
        self.policy, self.plan, self.t = policy, plan, 0

    def __call__(self, td: TensorDict) -> TensorDict:
        self.policy(td)
        td["action"] = torch.tensor(_candidate_of(td, self.plan[self.t]))
        self.t += 1
        return td


def retention(checkpoint: Path, task: str, iterations: int, copies: int = 1,
              agent: dict[str, object] | None = None,
              buffer: dict[str, object] | None = None) -> list[tuple[int, list[ProbeStep]]]:  # fmt: skip
    """Probe, store the plan ``copies`` times, then probe after each of ``iterations`` policy iterations.

    ``agent`` / ``buffer``: settings of the run's ``agent`` / ``buffer`` config to change for the
    updates (a loss variant, prioritised draws).
    Returns ``(Adam steps so far, probe)`` pairs, the first before any update.
    """
    from omegaconf import OmegaConf

    from bbrl import config
    from bbrl.rollout import run_episode
    from bbrl.tasks import load_known_solutions
    from bbrl.train import Timers, make_learner, restore_learner, update

    ckpt = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict) or "replay" not in ckpt or "config" not in ckpt:
        raise ValueError(f"{checkpoint}: --retain needs a training checkpoint (checkpoints/last.pt), not a policy file")
    cfg = OmegaConf.create(ckpt["config"])
    for group, file, changes in (("agent", "sf_dqn", agent), ("buffer", "uniform", buffer)):
        defaults = OmegaConf.load(config.CONF_DIR / group / f"{file}.yaml")
        for key, value in defaults.items():  # settings the checkpoint predates take today's defaults
            if key not in cfg[group]:
                cfg[group][key] = value
        for key, value in (changes or {}).items():
            if key not in cfg[group]:
                raise ValueError(f"{group}.{key}: no such training setting (settings: {', '.join(cfg[group])})")
            cfg[group][key] = value
    env = config.env_from(cfg)
    a = cfg.agent
    learner = make_learner(a, cfg.buffer, env, int(cfg.seed), torch.device("cpu"))
    restore_learner(ckpt, learner)
    names = [t.name for t in env.tasks]
    if task not in names:
        raise ValueError(f"no task {task!r} in the run's config (tasks: {', '.join(names)})")
    ti, plan, gamma = names.index(task), load_known_solutions()[task], float(a.gamma)
    policy = learner.policy
    policy.epsilon = 0.0
    out = [(learner.grad_steps, probe(env, policy, ti, plan, gamma)[0])]
    r = run_episode(env, _Scripted(policy, plan), ti, gamma=gamma, keep_transitions=True)
    for _ in range(int(copies)):
        learner.replay.add_episode(r.transitions, learner.target_version, max_blocks=env.tasks[ti].max_blocks)
    one = OmegaConf.merge(a, {"n_policy_iter": 1})
    images = (learner.replay.task_images, learner.replay.reward_fields)
    for _ in range(int(iterations)):
        update(learner, one, images, torch.device("cpu"), Timers())
        out.append((learner.grad_steps, probe(env, policy, ti, plan, gamma)[0]))
    env.close()
    return out


def table(name: str, steps: list[ProbeStep], solved: bool) -> str:
    """The probe of one task; the header says where the greedy policy would leave the plan (it may solve otherwise)."""
    off = [s.step for s in steps if s.rank != 0]
    gap = [s.ret - s.q_solution for s in steps]
    lines = [f"{name}: {len(steps)} steps, {'solved' if solved else 'NOT solved'} by the stored plan; greedy "
             + (f"leaves it at steps {off}" if off else "follows it at every step")
             + f"; mean G - Q(sol) {sum(gap) / len(gap):.2f}"
             + f" (reach part {sum(s.reach_ret - s.reach_solution for s in steps) / len(steps):.2f})"]  # fmt: skip
    for s in steps:
        lines.append(f"  step {s.step:2d}: rank {s.rank:3d} of {s.n_candidates:3d}   Q(sol) {s.q_solution:7.2f}   "
                     f"G {s.ret:7.2f}   Q(argmax) {s.q_argmax:7.2f}   reach: Q {s.reach_solution:6.2f} "
                     f"G {s.reach_ret:6.2f}")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bbrl.probe", description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", type=Path, help="policy.pt, a training checkpoint, or a run directory")
    parser.add_argument("--tasks", nargs="*", default=None, help="task names (default: every task of the config)")
    parser.add_argument(
        "--retain",
        type=int,
        default=0,
        metavar="K",
        help="retention test: store each task's plan, then K policy iterations (a checkpoint)",
    )
    parser.add_argument("--copies", type=int, default=1, help="with --retain: how many times the plan is stored")
    parser.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --retain: change a setting of the run's agent config (e.g. reach_count_weight=0.1)",
    )
    parser.add_argument(
        "--buffer",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --retain: change a setting of the run's buffer config (e.g. priority_alpha=0.6)",
    )
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/config.yaml")
    args = parser.parse_args(argv)
    if args.retain > 0:
        import yaml

        changes: dict[str, dict[str, object]] = {"agent": {}, "buffer": {}}
        for group, items in (("agent", args.agent), ("buffer", args.buffer)):
            for item in items:
                key, sep, value = item.partition("=")
                if not sep:
                    print(f"python -m bbrl.probe: --{group} expects KEY=VALUE, got {item!r}", file=sys.stderr)
                    return 2
                changes[group][key] = yaml.safe_load(value)
        for name in args.tasks or []:
            try:
                rows = retention(args.policy, name, args.retain, args.copies, changes["agent"], changes["buffer"])
            except (FileNotFoundError, ValueError) as e:
                print(f"python -m bbrl.probe: {e}", file=sys.stderr)
                return 2
            print(f"{name}: the stored plan stored {args.copies}x, then {args.retain} policy iterations")
            for steps_done, steps in rows:
                print(f"  after {steps_done:6d} Adam steps: ranks {[s.rank for s in steps]}   "
                      f"G - Q(sol) {[round(s.ret - s.q_solution, 2) for s in steps]}   of which reach "
                      f"{[round(s.reach_ret - s.reach_solution, 2) for s in steps]}")  # fmt: skip
        if not args.tasks:
            print("python -m bbrl.probe: --retain needs --tasks", file=sys.stderr)
            return 2
        return 0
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
        if not solutions.get(name):
            print(f"{name}: no stored solution")
            continue
        steps, solved = probe(env, policy, names.index(name), solutions[name], float(cfg.agent.gamma))
        print(table(name, steps, solved))
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
