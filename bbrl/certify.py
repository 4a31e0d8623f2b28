"""Certification against the rigid-body engine: do the structures we call stable stand?

Two questions, one command each:

``python -m bbrl.certify plans [--draws 20]`` replays every stored benchmark solution
(``conf/tasks/benchmark/known_solutions.json``) block by block in the engine world
(:mod:`bbrl.world`) and prints, per task: whether it stands at every step when placed
exactly, the fraction of noisy draws (paper noise: σ = 0.025 block on ``x`` and ``z``, 1° on
``theta``, open loop, each block released at its commanded pose plus one draw) in which it
stands at every step, and the smallest RBE margin along the plan. ``--out`` writes the table
as JSON (committed: ``outputs/reference/certification/plans.json``).

``python -m bbrl.certify threshold`` measures the robustness criterion of
:class:`bbrl.stability.ContactModel` against the engine: on sampled (state, candidate)
pairs (prefixes of the stored solutions and of seeded random rollouts, every candidate
feasible under the paper's plain RBE), whether the engine keeps ``state + candidate``
standing when placed exactly and under noisy draws, against whether each criterion
(``min_margin`` thresholds, contact insets) calls the candidate feasible. It prints the
confusion table: engine-falls-but-feasible and engine-stands-but-infeasible per criterion.

Pure numpy and pymunk (no torch). Nothing here decides training; it only measures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bbrl import stability
from bbrl.assembly import Assembly, Physics
from bbrl.backend import PlacementNoise
from bbrl.geometry import Block
from bbrl.stability import ContactModel
from bbrl.tasks import KNOWN_SOLUTIONS, Task, benchmark, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, EngineSettings, World

#: The paper's placement noise (Table 1: mean offsets 0.01–0.04 block): σ on x and z, and on theta.
PAPER_NOISE = PlacementNoise(xz=0.025, theta_deg=1.0)


def stands(blocks: Sequence[Block], engine: EngineSettings, noise: PlacementNoise | None = None,
           rng: np.random.Generator | None = None) -> tuple[bool, int]:  # fmt: skip
    """Place ``blocks`` one by one in a fresh engine world: ``(stood at every step, first step that fell or -1)``.

    With ``noise``, each block is released at its commanded pose plus one draw (open loop: the
    commands do not follow the noisy structure).
    """
    world = World(engine)
    for k, b in enumerate(blocks):
        noisy = noise.apply(b, rng) if noise is not None and rng is not None else None
        if world.place(b, noisy).collapsed:
            return False, k
    return True, -1


def margins_along(task: Task, blocks: Sequence[Block], contact: ContactModel) -> list[float]:
    """The RBE margin (λ of :func:`bbrl.stability.margins`) after each placement of a plan."""
    a, out = Assembly(task), []
    physics = Physics(contact=contact)
    for b in blocks:
        a = a.add(b)
        out.append(a.stability(physics, margin=True).margin)
    return out


@dataclass(frozen=True)
class PlanCertificate:
    """The engine's verdict on one plan."""

    task: str
    n_blocks: int
    exact_stands: bool
    exact_fell_at: int
    noisy_fraction: float
    draws: int
    min_margin: float
    seconds: float

    def as_dict(self) -> dict[str, object]:
        return {
            "task": self.task, "n_blocks": self.n_blocks, "exact_stands": self.exact_stands,
            "exact_fell_at_step": self.exact_fell_at + 1 if self.exact_fell_at >= 0 else None,
            "noisy_stand_fraction": round(self.noisy_fraction, 4), "draws": self.draws,
            "min_margin": round(self.min_margin, 4), "seconds": round(self.seconds, 2),
        }  # fmt: skip


def certify_plan(task: Task, blocks: Sequence[Block], engine: EngineSettings, draws: int, seed: int,
                 noise: PlacementNoise = PAPER_NOISE) -> PlanCertificate:  # fmt: skip
    """Exact and noisy engine replays of one plan, and its smallest margin under plain RBE."""
    t0 = time.perf_counter()
    ok, fell = stands(blocks, engine)
    rng = np.random.default_rng(seed)
    standing = sum(stands(blocks, engine, noise, rng)[0] for _ in range(draws))
    margin = min(margins_along(task, blocks, ContactModel(mu=engine.mu)), default=0.0)
    return PlanCertificate(task.name, len(blocks), ok, fell, standing / max(draws, 1), draws, margin,
                           time.perf_counter() - t0)  # fmt: skip


def certify_plans(solutions: dict[str, list[Block]], tasks: Sequence[Task], engine: EngineSettings,
                  draws: int, seed: int) -> list[PlanCertificate]:  # fmt: skip
    """Certificates of the tasks that have a stored solution (an unsolved entry has no placements)."""
    return [certify_plan(t, solutions[t.name], engine, draws, seed + i) for i, t in enumerate(tasks)
            if solutions.get(t.name)]  # fmt: skip


# ---------------------------------------------------------------------------------- thresholds

#: The criteria the threshold study compares: (label, ContactModel changes).
CRITERIA: tuple[tuple[str, dict[str, float]], ...] = (
    ("rbe", {}),
    *((f"min_margin={m:g}", {"min_margin": m}) for m in (0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.1, 0.15)),
    *((f"inset={i:g}", {"inset": i}) for i in (0.02, 0.05, 0.1)),
    ("min_margin=0.05+inset=0.02", {"min_margin": 0.05, "inset": 0.02}),
    ("side_mu=0", {"side_mu": 0.0}),
    ("min_margin=0.02+side_mu=0", {"min_margin": 0.02, "side_mu": 0.0}),
    ("min_margin=0.05+side_mu=0", {"min_margin": 0.05, "side_mu": 0.0}),
    *(
        (f"min_margin=0.02+side_mu=0+side_normal_z={z:g}", {"min_margin": 0.02, "side_mu": 0.0, "side_normal_z": z})
        for z in (0.3, 0.55, 0.9)
    ),
)


def sample_states(tasks: Sequence[Task], solutions: dict[str, list[Block]], physics: Physics, n_random: int,
                  seed: int) -> list[Assembly]:  # fmt: skip
    """Prefixes of the stored solutions and of seeded random feasible rollouts (exact placement)."""
    states = []
    for t in tasks:
        blocks = solutions.get(t.name, [])
        states += [Assembly(t, tuple(blocks[:k])) for k in range(len(blocks))]
    rng = np.random.default_rng(seed)
    for r in range(n_random):
        a = Assembly(tasks[r % len(tasks)])
        for _ in range(int(rng.integers(1, 9))):
            fs = a.feasible(physics)
            if len(fs) == 0:
                break
            a = a.add(fs.candidates.placement(int(rng.integers(len(fs)))).block)
        states.append(a)
    return states


def threshold_study(states: Sequence[Assembly], engine: EngineSettings, per_state: int, draws: int,
                    seed: int) -> dict[str, object]:  # fmt: skip
    """Engine verdicts vs criteria on (state, candidate) pairs; the confusion counts per criterion."""
    rng = np.random.default_rng(seed)
    plain = Physics(contact=ContactModel(mu=engine.mu))
    rows = []
    for a in states:
        ok, _ = stands(a.blocks, engine)
        if not ok:
            continue  # judge candidates only on states that stand
        fs = a.feasible(plain).candidates
        if len(fs) == 0:
            continue
        pick = rng.choice(len(fs), size=min(per_state, len(fs)), replace=False)
        for i in sorted(pick.tolist()):
            cand = fs.placement(i).block
            world = World(engine)
            world.reset(a.blocks)
            exact_falls = world.place(cand).collapsed
            noisy_falls = 0
            for _ in range(draws):
                world.reset(a.blocks)
                noisy_falls += world.place(cand, PAPER_NOISE.apply(cand, rng)).collapsed
            polys = [*list(a.polygons), cand.polygon]
            verdicts = {}
            for label, changes in CRITERIA:
                verdicts[label] = stability.check(polys, ContactModel(mu=engine.mu, **changes), margin=False).stable
            rows.append({"exact_falls": bool(exact_falls), "noisy_fall_fraction": noisy_falls / max(draws, 1),
                         "feasible": verdicts})  # fmt: skip
    table = {}
    for label, _ in CRITERIA:
        feas = np.array([r["feasible"][label] for r in rows])
        falls = np.array([r["exact_falls"] for r in rows])
        noisy = np.array([r["noisy_fall_fraction"] for r in rows])
        table[label] = {
            "feasible": int(feas.sum()),
            "falls_but_feasible": int((falls & feas).sum()),
            "stands_but_infeasible": int((~falls & ~feas).sum()),
            "noisy_fall_rate_of_feasible": round(float(noisy[feas].mean()) if feas.any() else 0.0, 4),
        }
    return {"pairs": len(rows), "exact_falls": int(sum(r["exact_falls"] for r in rows)),
            "noisy_draws_per_pair": draws, "criteria": table}  # fmt: skip


def _print_plans(certs: Sequence[PlanCertificate]) -> None:
    print(f"{'task':26s} {'blocks':>6s} {'exact':>6s} {'noisy':>6s} {'margin':>7s} {'s':>6s}")
    for c in certs:
        exact = "yes" if c.exact_stands else f"no@{c.exact_fell_at + 1}"
        print(f"{c.task:26s} {c.n_blocks:6d} {exact:>6s} {c.noisy_fraction:6.2f} {c.min_margin:7.3f} {c.seconds:6.1f}")
    print(f"exact {sum(c.exact_stands for c in certs)}/{len(certs)}; "
          f"noisy >= 0.9 on {sum(c.noisy_fraction >= 0.9 for c in certs)}/{len(certs)}; "
          f"mean noisy fraction {np.mean([c.noisy_fraction for c in certs]):.3f}")  # fmt: skip


def _print_thresholds(study: dict[str, object]) -> None:
    print(f"{study['pairs']} (state, candidate) pairs feasible under plain RBE; {study['exact_falls']} fall in the "
          f"engine when placed exactly; {study['noisy_draws_per_pair']} noisy draws per pair")  # fmt: skip
    print(f"{'criterion':28s} {'feasible':>8s} {'falls&feas':>10s} {'stands&infeas':>13s} {'noisy falls|feas':>16s}")
    for label, r in study["criteria"].items():  # type: ignore[union-attr]
        print(f"{label:28s} {r['feasible']:8d} {r['falls_but_feasible']:10d} {r['stands_but_infeasible']:13d} "
              f"{r['noisy_fall_rate_of_feasible']:16.3f}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """``python -m bbrl.certify plans|threshold [options]``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plans", help="replay the stored benchmark solutions in the engine")
    p.add_argument("--draws", type=int, default=20)
    p.add_argument("--solutions", type=Path, default=KNOWN_SOLUTIONS)
    p.add_argument("--tasks", nargs="*", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    t = sub.add_parser("threshold", help="confusion table of robustness criteria against the engine")
    t.add_argument("--random-states", type=int, default=150)
    t.add_argument("--per-state", type=int, default=12)
    t.add_argument("--draws", type=int, default=3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    tasks = benchmark()
    engine = DEFAULT_SETTINGS
    if args.cmd == "plans":
        if args.tasks:
            tasks = [x for x in tasks if x.name in args.tasks or x.name.split("_")[0] in args.tasks]
        solutions = load_known_solutions(args.solutions)
        certs = certify_plans(solutions, tasks, engine, args.draws, args.seed)
        _print_plans(certs)
        missing = [t.name for t in tasks if not solutions.get(t.name)]
        if missing:
            print(f"no stored solution: {', '.join(missing)}")
        command = " ".join(["python -m bbrl.certify", *(sys.argv[1:] if argv is None else argv)])
        result: dict[str, object] = {"command": command,
                                     "noise": {"xz": PAPER_NOISE.xz, "theta_deg": PAPER_NOISE.theta_deg},
                                     "release": engine.release, "tasks": [c.as_dict() for c in certs]}  # fmt: skip
    else:
        states = sample_states(tasks, load_known_solutions(), Physics(contact=ContactModel(mu=engine.mu)),
                               args.random_states, args.seed)  # fmt: skip
        result = threshold_study(states, engine, args.per_state, args.draws, args.seed)
        _print_thresholds(result)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
