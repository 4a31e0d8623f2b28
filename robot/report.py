"""Closed-loop report: beam planner and learned policy on the 15 tasks in the simulated cell (paper §5.2, Table 1).

``python -m robot.report --seeds 0 1 2 --out outputs/reference/closed_loop`` runs
:func:`bbrl.deploy.deploy` (``env=robot robot=sim policy=beam tasks=all``) once per seed and
variant, with the SimDriver's placement noise set so that the measured offsets match the
paper's Table 1 (average 0.01–0.04 block, maximum about 0.09), and writes small files only:

* ``{variant}_seed{S}_summary.json`` — each run's ``deploy_summary.json``;
* ``summary.json`` — per variant: per task successes over seeds, mean/max offset; per seed
  tasks solved out of 15 and the offsets; the settings; the paper's Table 1;
* ``README.md`` — the tables.

The simulated cell is the rigid-body engine world (:mod:`bbrl.world`): a block falls when the
engine says so. Variants: ``beam`` (the default robust physics, ``physics=robust``),
``beam_rbe`` (``physics=rbe``: the paper's plain RBE, a paper-literal ablation), ``beam_unmasked``
(``env.backend.reachability_mask=false``: reachability checked only after the choice) and ``learned``
(the trained successor-feature policy of the same seed,
``--checkpoints 'RUN_DIR_PATTERN_{seed}'``). Run directories with the step logs go to ``--runs`` (git-ignored); a
variant and seed whose summary is already in ``--out`` is not run again unless ``--force``.

One episode of a run replays alone with the noise it met there: the run's ``command`` (in its summary) with
``tasks.names=[TASK] env.backend.first_episode=K`` for the K-th task of ``tasks=all``
(:class:`robot.backend.RobotBackend`).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

from bbrl import config
from bbrl.deploy import deploy
from bbrl.progress import progress_bar

log = logging.getLogger(__name__)

#: The paper's Table 1 (real ABB CRB 15000): task number → (successes, trials, avg offset, max offset).
PAPER_TABLE_1 = {
    1: (1, 1, 0.04, 0.08), 2: (1, 1, 0.01, 0.03), 3: (1, 1, 0.03, 0.08), 4: (0, 4, 0.03, 0.06),
    5: (1, 1, 0.03, 0.08), 6: (1, 1, 0.01, 0.03), 7: (0, 6, 0.04, 0.09), 8: (1, 1, 0.01, 0.01),
    9: (1, 2, 0.02, 0.05), 10: (1, 1, 0.01, 0.01), 11: (1, 2, 0.03, 0.05), 12: (1, 1, 0.01, 0.04),
    14: (1, 1, 0.01, 0.03), 15: (1, 1, 0.03, 0.04),
}  # fmt: skip
PAPER_SOLVED = 12  # of 15; task 13 was not attempted

VARIANTS = {
    "beam": [],
    "beam_rbe": ["physics=rbe"],
    "beam_unmasked": ["env.backend.reachability_mask=false"],  # reachability checked only after the choice
    "learned": [],  # the trained policy of the same seed: --checkpoints PATTERN with {seed}
}


def run_overrides(seed: int, beam_width: int, noise_xz: float, noise_theta_deg: float,
                  checkpoint: str | None = None) -> list[str]:  # fmt: skip
    policy = ["policy=beam", f"beam_width={beam_width}"] if checkpoint is None else [
        "policy=checkpoint", f"checkpoint={checkpoint}"]  # fmt: skip
    return [
        "env=robot", "robot=sim", *policy, "tasks=all", f"seed={seed}",
        f"robot.driver.noise_xz={noise_xz}", f"robot.driver.noise_theta_deg={noise_theta_deg}",
        "record=false", "frames=false",
    ]  # fmt: skip


class _NoPlanLog(logging.Handler):
    """Collects the beam planner's "no plan from the observed state" warnings (:class:`bbrl.planners.BeamPolicy`)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.events: list[dict[str, object]] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith("beam planner: no plan") and len(record.args or ()) >= 2:
            task, blocks = record.args[:2]  # type: ignore[index]
            self.events.append({"task": str(task), "observed_blocks": int(blocks)})


def run_one(variant: str, seed: int, args: argparse.Namespace) -> dict[str, object]:
    """One deploy run; returns its summary (and copies it to ``args.out``).

    The summary gets ``no_plan``: every time the beam planner found no plan from an observed
    state (task, observed blocks), so a greedy fallback is never silent.
    """
    checkpoint = None
    if variant == "learned":
        if not args.checkpoints:
            raise SystemExit("the learned variant needs --checkpoints PATTERN, e.g. outputs/train/run_seed{seed}")
        checkpoint = args.checkpoints.format(seed=seed)
    overrides = run_overrides(seed, args.beam_width, args.noise_xz, args.noise_theta_deg, checkpoint)
    overrides += VARIANTS[variant]
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose("deploy", overrides=overrides)
    run_dir = args.runs / variant / f"seed{seed}"
    t0 = time.perf_counter()
    no_plan = _NoPlanLog()
    planner_log = logging.getLogger("bbrl.planners")
    if planner_log.getEffectiveLevel() > logging.WARNING:
        planner_log.setLevel(logging.WARNING)
    planner_log.addHandler(no_plan)
    try:
        summary = deploy(cfg, run_dir)
    finally:
        planner_log.removeHandler(no_plan)
    summary["seconds"] = round(time.perf_counter() - t0, 1)
    summary["no_plan"] = no_plan.events
    summary["command"] = "python -m bbrl.deploy " + " ".join(overrides)
    target = args.out / f"{variant}_seed{seed}_summary.json"
    target.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return summary


def _offsets(summaries: list[dict[str, object]], task: str | None = None) -> tuple[float | None, float | None]:
    """Mean (weighted by the number of measured placements) and max offset over runs, for a task or in total."""
    entries = [s["totals"] if task is None else s["tasks"][task] for s in summaries]
    entries = [e for e in entries if e["n_offsets"]]
    if not entries:
        return None, None
    n = sum(e["n_offsets"] for e in entries)
    mean = sum(e["avg_offset"] * e["n_offsets"] for e in entries) / n
    return round(mean, 4), round(max(e["max_offset"] for e in entries), 4)


def _detailed(entry: dict[str, object]) -> list[str]:
    """A task's outcomes with each collapse replaced by its kind (``collapse:fell`` and so on)."""
    kinds = iter(entry.get("collapse_kinds", []))
    return [f"collapse:{next(kinds, '?')}" if o == "collapse" else o for o in entry["outcomes"]]


def aggregate(runs: dict[str, dict[int, dict[str, object]]]) -> dict[str, object]:
    """Per variant: per task and per seed results, and totals over seeds."""
    out: dict[str, object] = {}
    for variant, by_seed in runs.items():
        seeds = sorted(by_seed)
        summaries = [by_seed[s] for s in seeds]
        tasks = list(summaries[0]["tasks"])
        per_task = {}
        for t in tasks:
            avg, mx = _offsets(summaries, t)
            per_task[t] = {
                "successes": sum(s["tasks"][t]["successes"] for s in summaries),
                "trials": sum(s["tasks"][t]["trials"] for s in summaries),
                "outcomes": [o for s in summaries for o in _detailed(s["tasks"][t])],
                "avg_offset": avg,
                "max_offset": mx,
            }
        avg, mx = _offsets(summaries)
        solved = [s["totals"]["tasks_solved"] for s in summaries]
        out[variant] = {
            "seeds": seeds,
            "tasks": per_task,
            "per_seed": {
                str(s): {
                    k: by_seed[s]["totals"][k]
                    for k in ("tasks_solved", "tasks", "avg_offset", "max_offset", "n_offsets", "outcomes")
                }  # fmt: skip
                | {"seconds": by_seed[s].get("seconds"), "no_plan": by_seed[s].get("no_plan")}
                for s in seeds
            },
            "totals": {
                "tasks_solved_per_seed": solved,
                "mean_tasks_solved": round(float(np.mean(solved)), 2),
                "tasks_solved_in_any_seed": sum(e["successes"] > 0 for e in per_task.values()),
                "tasks": len(tasks),
                "avg_offset": avg,
                "max_offset": mx,
                "n_offsets": sum(s["totals"]["n_offsets"] for s in summaries),
            },
            "settings": summaries[0]["settings"],
        }
    return out


def readme(agg: dict[str, object], args: argparse.Namespace) -> str:
    """The report as Markdown: the side-by-side table per task and the totals per seed."""
    variants = list(agg)
    seeds = agg[variants[0]]["seeds"]
    st = agg[variants[0]]["settings"]  # the settings the runs were made with (the summaries may be older)
    width, nxz, nth = st["beam_width"], st["driver"]["noise_xz"], st["driver"]["noise_theta_deg"]
    lines = [
        "# Closed loop in the simulated cell: " + ", ".join(variants) + "; 15 tasks",
        "",
        f"`python -m robot.report --seeds {' '.join(map(str, seeds))} --out {args.out} --variants {' '.join(variants)}"
        + (f" --checkpoints '{args.checkpoints}'" if args.checkpoints else "")
        + "` "
        f"(beam width {width}, `SimDriver` noise σ = {nxz} block on x and z, {nth}° on θ; "
        "`SyntheticCamera` + ArUco perception; one trial per task and seed). "
        "Each run is `python -m bbrl.deploy env=robot robot=sim policy=beam tasks=all seed=S "
        f"beam_width={width} robot.driver.noise_xz={nxz} robot.driver.noise_theta_deg={nth}`; `beam_rbe` adds "
        "`physics=rbe` (the paper's plain RBE instead of the robust default); `beam_unmasked` adds "
        "`env.backend.reachability_mask=false` (unreachable placements are offered, and aborted after the choice); "
        "`learned` runs `policy=checkpoint checkpoint=RUN` "
        "(the trained run of the same seed) instead of the planner.",
        "",
        "S: solved seeds / seeds; offsets: placement offset (observed − commanded, normalised by the block "
        "size) over the placements the camera measured and that did not collapse, mean / max over seeds. "
        "Paper: Table 1, the real ABB CRB 15000 with the learned policy (S = successes / attempts).",
        "",
    ]
    head = "| task | " + " | ".join(f"{v} S | {v} avg | {v} max | {v} outcomes" for v in variants)
    lines += [head + " | paper S | paper avg | paper max |", "|---" * (1 + 4 * len(variants) + 3) + "|"]

    def f(x):
        return "–" if x is None else f"{x:.3f}"

    for t in agg[variants[0]]["tasks"]:
        num = int(t[1:3])
        row = [t]
        for v in variants:
            e = agg[v]["tasks"][t]
            short = {"solved": "S", "collapse:fell": "F", "collapse:unstable": "U", "collapse:env_check": "V",
                     "aborted": "A", "dead_end": "D", "max_blocks": "M", "error": "E"}  # fmt: skip
            row += [f"{e['successes']}/{e['trials']}", f(e["avg_offset"]), f(e["max_offset"]),
                    "".join(short.get(o, "?") for o in e["outcomes"])]  # fmt: skip
        p = PAPER_TABLE_1.get(num)
        row += [f"{p[0]}/{p[1]}", f"{p[2]:.2f}", f"{p[3]:.2f}"] if p else ["not run", "–", "–"]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Outcomes, one letter per seed: S solved; F collapse, a block fell; U collapse, nothing moved but "
              "the observed structure fails the backend's stability check; V collapse declared by the env's check of "
              "the observed state only (noise put a block out of bounds or too close to an obstacle); "
              "A aborted (no clear approach for the gripper, or the pick failed); "
              "D dead end (no feasible placement left); M max blocks (the block budget ran out: the plan's "
              "blocks, placed with drift, missed a target, or the beam planner found no plan from an observed state "
              "(the last column of the table below) and fell back to its greedy choice); E error.", "",
              "| variant | seed | tasks solved | avg offset | max offset | measured placements | outcomes | "
              "no plan from an observed state | s |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for v in variants:
        for s, e in agg[v]["per_seed"].items():
            outcomes = ", ".join(f"{k} {n}" for k, n in e["outcomes"].items())
            events = e.get("no_plan")
            no_plan = "–" if events is None else (", ".join(f"{x['task'][:3]}@{x['observed_blocks']}"
                                                            for x in events) or "none")  # fmt: skip
            lines.append(f"| {v} | {s} | {e['tasks_solved']}/{e['tasks']} | {f(e['avg_offset'])} | "
                         f"{f(e['max_offset'])} | {e['n_offsets']} | {outcomes} | {no_plan} | "
                         f"{e['seconds']} |")  # fmt: skip
        tot = agg[v]["totals"]
        lines.append(f"| {v} | all | {tot['mean_tasks_solved']:.2f}/{tot['tasks']} mean; "
                     f"{tot['tasks_solved_in_any_seed']}/{tot['tasks']} in any seed | {f(tot['avg_offset'])} | "
                     f"{f(tot['max_offset'])} | {tot['n_offsets']} | | | |")  # fmt: skip
    lines += ["", f"Paper (real robot, learned policy): {PAPER_SOLVED}/15 tasks solved, 10 at the first attempt; "
              "offsets 0.01–0.04 average, 0.09 maximum.", ""]  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--out", type=Path, default=Path("outputs/reference/closed_loop"))
    p.add_argument("--runs", type=Path, default=Path("outputs/closed_loop_runs"), help="run directories (ignored)")
    p.add_argument("--variants", nargs="+", default=["beam"], choices=list(VARIANTS))
    p.add_argument("--checkpoints", default=None, help="trained runs for the learned variant, with {seed}")
    p.add_argument("--beam-width", type=int, default=64)
    p.add_argument("--noise-xz", type=float, default=0.025)
    p.add_argument("--noise-theta-deg", type=float, default=1.0)
    p.add_argument("--force", action="store_true", help="run again even if a summary is in --out")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("bbrl.deploy").setLevel(logging.INFO)
    logging.getLogger("bbrl.planners").setLevel(logging.WARNING)  # "no plan from the observed state" is said
    args.out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, dict[int, dict[str, object]]] = {}
    with progress_bar(len(args.variants) * len(args.seeds), "closed loop", unit="run") as bar:
        for variant in args.variants:
            for seed in args.seeds:
                done = args.out / f"{variant}_seed{seed}_summary.json"
                if done.exists() and not args.force:
                    summary = json.loads(done.read_text(encoding="utf-8"))
                else:
                    summary = run_one(variant, seed, args)
                runs.setdefault(variant, {})[seed] = summary
                tot = summary["totals"]
                bar.write(f"{variant} seed {seed}: solved {tot['tasks_solved']}/{tot['tasks']}, offsets avg "
                          f"{tot['avg_offset']} max {tot['max_offset']} ({summary.get('seconds')} s)")  # fmt: skip
                bar.update()
    agg = aggregate(runs)
    (args.out / "summary.json").write_text(json.dumps(agg, indent=1) + "\n", encoding="utf-8")
    (args.out / "README.md").write_text(readme(agg, args), encoding="utf-8")
    print(readme(agg, args))


if __name__ == "__main__":
    main()
