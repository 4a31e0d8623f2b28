r"""The paper-protocol report: a multi-seed summary and its tables, read from training run directories.

::

    python -m bbrl.protocol --out outputs/reference/paper_protocol \\
        --seed 0=outputs/reference/paper_protocol/seed0 --seed 1=... --seed 2=... \\
        [--ablation NAME=RUN_DIR ...]

writes ``OUT/summary.json`` (``{"seeds": {"0": {"solved_at": {"10": n, "50": n}, "best": n, ...}}}``) and
``OUT/tables.md``: solved tasks after 10 and 50 episodes counted twice (targets reached; and
reached by a structure that stands in the engine at every step, placed exactly), the first
episode in which any rollout solved each task, the greedy outcomes, where the time went, and
one line per ablation run with its change from the seeds' configuration (computed from the
resolved configs, not typed by hand). Everything comes from each run's ``metrics.csv``,
``records.csv``, ``config_resolved.yaml`` and, when present, ``eval.json``
(:mod:`bbrl.tracking`), so a run that was stopped early is reported over the episodes it ran.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import yaml

#: config keys that do not change what is learned (where and how a run logs, threads, resuming)
_NOT_A_CHANGE = ("seed", "torch_threads", "resume", "stop_after_episode", "logger.", "hydra.", "device")
#: metrics.csv time columns summed over the run, in the order of the time table
TIME_COLUMNS = (
    ("episode total", "perf/episode_s"),
    ("Adam steps", "perf/update_s"),
    ("target argmax", "perf/target_select_s"),
    ("rollouts", "perf/rollout_s"),
    ("of which U-Net", "perf/inference_s"),
    ("greedy pass", "perf/greedy_s"),
    ("engine check", "perf/engine_check_s"),
)


@dataclass(frozen=True)
class Run:
    """One training run directory, read back."""

    path: Path
    solved: list[int]  # greedy pass after each episode
    standing: list[int]  # of those, standing in the engine at every step (-1: not measured by that run)
    n_tasks: int
    tasks: list[str]
    first_success: dict[str, int | None]  # first episode any rollout solved the task
    first_standing_success: dict[str, int | None]
    greedy_outcomes: dict[str, int]
    seconds: dict[str, float]  # TIME_COLUMNS summed over the run
    wall_clock_s: float
    final_eval_solved: int | None
    final_eval_outcomes: dict[str, int] | None
    config: dict

    @property
    def episodes(self) -> int:
        return len(self.solved)


def first_successes(records: list[dict], tasks: list[str]) -> tuple[dict[str, int | None], dict[str, int | None]]:
    """Per task, the first episode in which any rollout solved it, and solved it standing (``None``: never).

    ``records`` are rows of ``records.csv`` (:data:`bbrl.tracking.RECORD_FIELDS`) in episode order. A
    ``demo`` row (a stored solution replayed, ``agent.demo_episodes``: :mod:`bbrl.demonstration`) is not
    a rollout of the learner and never counts; nor does a ``replay`` row (a solution one of the learner's
    rollouts found before, rebuilt: ``agent.solution_replays``), which repeats an earlier success.
    """
    first: dict[str, int | None] = dict.fromkeys(tasks)
    first_standing: dict[str, int | None] = dict.fromkeys(tasks)
    for r in records:
        if str(r.get("kind")) in ("demo", "replay"):
            continue
        if str(r["solved"]) == "True" and first[str(r["task"])] is None:
            first[str(r["task"])] = int(r["episode"])
        if str(r.get("stands")) == "True" and first_standing[str(r["task"])] is None:
            first_standing[str(r["task"])] = int(r["episode"])
    return first, first_standing


def read_run(path: Path) -> Run:
    """Read a run directory written by :mod:`bbrl.train`; a clear error names what is missing."""
    path = Path(path)
    for name in ("metrics.csv", "records.csv", "config_resolved.yaml"):
        if not (path / name).is_file():
            raise FileNotFoundError(f"{path}: no {name} (not a bbrl.train run directory?)")
    with open(path / "metrics.csv", newline="", encoding="utf-8") as f:
        metrics = list(csv.DictReader(f))
    if not metrics:
        raise ValueError(f"{path / 'metrics.csv'}: no episode finished")
    with open(path / "records.csv", newline="", encoding="utf-8") as f:
        records = list(csv.DictReader(f))
    tasks = list(dict.fromkeys(r["task"] for r in records))
    first, first_standing = first_successes(records, tasks)
    outcomes: Counter[str] = Counter()
    for r in records:
        if r.get("kind", "greedy") == "greedy":  # runs before the kind column recorded only greedy passes
            outcomes[r["outcome"]] += 1
    seconds = {label: sum(float(m.get(col) or 0.0) for m in metrics) for label, col in TIME_COLUMNS}
    final, final_outcomes = None, None
    if (path / "eval.json").is_file():
        evaluation = json.loads((path / "eval.json").read_text(encoding="utf-8"))["summary"]
        final, final_outcomes = int(evaluation["solved"]), dict(evaluation.get("outcomes") or {})
    return Run(
        path=path,
        solved=[int(float(m["train/solved_tasks"])) for m in metrics],
        # runs before the engine check have no standing count: reported as not measured (-1)
        standing=[int(float(m.get("train/solved_standing") or -1)) for m in metrics],
        n_tasks=int(float(metrics[0]["train/n_tasks"])),
        tasks=tasks,
        first_success=first,
        first_standing_success=first_standing,
        greedy_outcomes=dict(sorted(outcomes.items())),
        seconds=seconds,
        wall_clock_s=float(metrics[-1]["perf/elapsed_s"]),
        final_eval_solved=final,
        final_eval_outcomes=final_outcomes,
        config=yaml.safe_load((path / "config_resolved.yaml").read_text(encoding="utf-8")),
    )


def _best(counts: list[int]) -> tuple[int, int]:
    best = max(counts)
    return best, counts.index(best) + 1


def seed_summary(run: Run) -> dict[str, object]:
    """The run's entry of ``summary.json``."""
    best, at = _best(run.solved)
    best_s, at_s = _best(run.standing)
    return {
        "episodes": run.episodes,
        "solved_at": {str(e): run.solved[e - 1] for e in (10, 50) if e <= run.episodes},
        "best": best,
        "best_episode": at,
        "solved_standing_at": {str(e): run.standing[e - 1] for e in (10, 50) if e <= run.episodes},
        "best_standing": best_s,
        "best_standing_episode": at_s,
        "wall_clock_s": round(run.wall_clock_s, 1),
        "final_eval_solved": run.final_eval_solved,
        "final_eval_outcomes": run.final_eval_outcomes,
        "first_success": run.first_success,
        "first_standing_success": run.first_standing_success,
        "greedy_outcomes_all_episodes": run.greedy_outcomes,
        "seconds": {k: round(v, 1) for k, v in run.seconds.items()},
    }


def _flatten(tree: object, prefix: str = "") -> dict[str, object]:
    if isinstance(tree, dict):
        out: dict[str, object] = {}
        for k, v in tree.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: tree}


def config_change(config: dict, reference: dict) -> list[str]:
    """``key=value`` for every setting of ``config`` that differs from ``reference`` (logging etc. ignored).

    ``key=(absent)``: ``config`` lacks the setting; ``key=value (new)``: ``reference`` predates it.
    """
    a, b = _flatten(config), _flatten(reference)
    keys = sorted(
        k
        for k in set(a) | set(b)
        if not k.startswith(_NOT_A_CHANGE) and k.rsplit(".", 1)[-1] != "seed" and a.get(k) != b.get(k)
    )  # a component's own seed follows the run's seed
    return [f"{k}={a[k]} (new)" if k not in b else f"{k}={a.get(k, '(absent)')}" for k in keys]


def _cell(run: Run, episode: int) -> str:
    if episode > run.episodes:
        return "–"
    standing = run.standing[episode - 1]
    return f"{run.solved[episode - 1]} / {'n/a' if standing < 0 else standing}"


def tables(seeds: dict[str, Run], ablations: dict[str, Run]) -> str:
    """The report's markdown tables."""
    lines = [
        "Solved tasks on the greedy pass after each episode, counted twice: targets reached / targets reached by a "
        "structure that stands in the engine at every step when placed exactly.",
        "",
        "| seed | after 10 episodes | after 50 | best (episode) | best standing (episode) | final evaluation "
        "| wall clock |",
        "|---|---|---|---|---|---|---|",
    ]
    for s, r in seeds.items():
        b, e = _best(r.solved)
        bs, es = _best(r.standing)
        final = "–" if r.final_eval_solved is None else str(r.final_eval_solved)
        lines.append(f"| {s} | {_cell(r, 10)} | {_cell(r, 50)} | {b} ({e}) | {bs} ({es}) | {final} "
                     f"| {r.wall_clock_s:.0f} s |")  # fmt: skip
    lines += ["", "Solved tasks per episode (greedy pass; standing in brackets where fewer):", ""]
    for s, r in seeds.items():
        per = [str(a) if a == b else f"{a} ({b})" for a, b in zip(r.solved, r.standing, strict=True)]
        lines.append(f"- seed {s}: {', '.join(per)}")
    tasks = next(iter(seeds.values())).tasks
    lines += [
        "",
        "First training episode in which any rollout (greedy, exploring or restarted) solved each task (– never; "
        "in brackets: with a structure that stands in the engine):",
        "",
        "| task | " + " | ".join(f"seed {s}" for s in seeds) + " |",
        "|---|" + "---|" * len(seeds),
    ]
    for t in tasks:
        cells = []
        for r in seeds.values():
            f, fs = r.first_success.get(t), r.first_standing_success.get(t)
            cells.append(f"{'–' if f is None else f} ({'–' if fs is None else fs})")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    for s, r in seeds.items():
        found = sum(v is not None for v in r.first_success.values())
        by20 = sum(v is not None and v <= 20 for v in r.first_success.values())
        lines.append(f"\nSeed {s}: {found} of {len(tasks)} tasks solved by some rollout, {by20} by episode 20.")
    lines += ["", f"Outcomes of the greedy passes over all episodes ({len(tasks)} per episode):", ""]
    for s, r in seeds.items():
        lines.append(f"- seed {s}: " + ", ".join(f"{k} {v}" for k, v in r.greedy_outcomes.items()))
    lines += [
        "",
        "Where the time goes (seconds summed over the run, from `metrics.csv`):",
        "",
        "| seed | " + " | ".join(label for label, _ in TIME_COLUMNS) + " |",
        "|---|" + "---|" * len(TIME_COLUMNS),
    ]
    for s, r in seeds.items():
        lines.append(f"| {s} | " + " | ".join(f"{r.seconds[label]:.0f}" for label, _ in TIME_COLUMNS) + " |")
    if ablations:
        reference = next(iter(seeds.values()))
        lines += [
            "",
            f"Ablations (change from seed {next(iter(seeds))}'s configuration, computed from the resolved configs; "
            "(new): a setting that configuration predates, at the value the ablation ran with; "
            "compare over the same episodes):",
            "",
            "| run | change | episodes | after 10 | after 50 | best | mean solved over its episodes "
            "| seeds' mean over the same episodes |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, r in ablations.items():
            change = ", ".join(f"`{c}`" for c in config_change(r.config, reference.config)) or "(none)"
            n = r.episodes
            ours = sum(r.solved) / n
            theirs = sum(sum(x.solved[:n]) / min(n, x.episodes) for x in seeds.values()) / len(seeds)
            lines.append(f"| {name} | {change} | {n} | {_cell(r, 10)} | {_cell(r, 50)} | {max(r.solved)} "
                         f"| {ours:.2f} | {theirs:.2f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _pairs(items: list[str], flag: str) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"{flag} expects NAME=RUN_DIR, got {item!r}")
        out[name] = Path(path)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bbrl.protocol", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", action="append", default=[], metavar="SEED=RUN_DIR", help="a default-config run")
    p.add_argument("--ablation", action="append", default=[], metavar="NAME=RUN_DIR", help="a variant run")
    p.add_argument("--out", type=Path, required=True, help="writes OUT/summary.json and OUT/tables.md")
    args = p.parse_args(argv)
    if not args.seed:
        raise SystemExit("give at least one --seed SEED=RUN_DIR")
    try:
        seeds = {s: read_run(d) for s, d in _pairs(args.seed, "--seed").items()}
        ablations = {n: read_run(d) for n, d in _pairs(args.ablation, "--ablation").items()}
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from None
    args.out.mkdir(parents=True, exist_ok=True)
    reference = next(iter(seeds.values())).config
    summary = {
        "seeds": {s: seed_summary(r) for s, r in seeds.items()},
        "ablations": {
            n: {
                "change": config_change(r.config, reference),
                "solved": r.solved,
                "solved_standing": r.standing,
                **seed_summary(r),
            }  # fmt: skip
            for n, r in ablations.items()
        },
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    text = tables(seeds, ablations)
    (args.out / "tables.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
