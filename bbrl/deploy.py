"""The closed loop on a robot cell: ``python -m bbrl.deploy env=robot robot=sim|dry_run|rws policy=beam|checkpoint``.

The same environment, specs and policy modules as in simulation; only the backend differs
(``env=robot`` instantiates ``robot.backend.RobotBackend`` through Hydra's ``_target_`` —
``bbrl`` never imports ``robot``). Each step: the policy picks a feasible placement of the
*observed* state, the backend places it, the camera and ArUco perception report where the
blocks really are, and the episode goes on from there (paper §4.3, Fig. 2).

Per run directory:

* ``steps.jsonl`` — one line per step: task, trial, marker id, commanded pose, detected pose
  (the perception of the new block, ``null`` when its marker was missed) and observed pose
  (what the loop goes on from), offset (block units), detection residuals, missed/moved
  markers, collapse flag, pick attempts, the env's outcome after the step, timings (the
  backend's phases, ``policy_s`` and ``step_s``); an episode that raised gets one more line
  with ``error`` and ``error_type``;
* ``frames/`` — the camera frames (when the backend saves them);
* ``recordings/*.rrd`` — Rerun recordings with the camera image and the detected blocks;
* ``deploy_summary.json`` — per task: trials, successes, outcomes, mean and max placement
  offset normalised by the block size (the paper's Table 1), the planner's replans, how often a plan
  not robust to placement noise was replaced by one that is (``robust_replans``) and how often a plan
  that falls in the engine even placed exactly was taken (``falling_plans``), how often the task's stored
  solution was taken as the last resort from the empty assembly (``stored_plans``), the observed block
  counts where it found no plan (``no_plan_at_blocks``), and totals.

Offsets count only blocks whose new marker the camera detected on a moving cell (not a
dry run, not a missed marker, not a step that collapsed). An exception inside an episode
(an RWS timeout, a camera that returns no frame) ends that episode with outcome ``error``
and the run goes on with the next one; ``KeyboardInterrupt`` stops the run, and the
summary of the finished episodes is still written. ``trials=N`` repeats every task N
times. A live RWS run needs ``robot.driver.live=true``; the default is a dry run. Every
setting is in ``conf/deploy.yaml`` and reaches the object it configures at construction;
a progress bar counts the episodes when stderr is a terminal.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import TextIO

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from bbrl import config
from bbrl.env import OUTCOMES, AssemblyEnv
from bbrl.evaluate import policy_from
from bbrl.progress import progress_bar
from bbrl.rollout import EpisodeResult, StepRecord, recording_path, run_episode
from bbrl.tasks import Task

log = logging.getLogger(__name__)
config.register()

#: The outcome of an episode that raised (not one of the env's OUTCOMES: the env never saw it end).
ERROR = "error"


class _TimedPolicy:
    """Wraps a policy to measure its decision time separately from the backend's execution."""

    def __init__(self, policy) -> None:
        self.policy = policy
        self.last_s = 0.0

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        t0 = time.perf_counter()
        out = self.policy(td)
        self.last_s = time.perf_counter() - t0
        return out


def _step_line(task: str, trial: int, rec: StepRecord, outcome: str, policy_s: float) -> dict[str, object]:
    info = rec.info
    return {
        "task": task,
        "trial": trial,
        "step": rec.step,
        "marker_id": info.get("marker_id"),
        "commanded": rec.commanded,
        "detected": info.get("detected"),
        "observed": rec.executed,
        "observed_source": info.get("observed_source"),
        "offset": info.get("offset"),
        "offset_theta_deg": info.get("offset_theta_deg"),
        "residuals": info.get("residuals"),
        "reprojection_error_px": info.get("reprojection_error_px"),
        "missed": info.get("missed"),
        "moved": info.get("moved"),
        "collapse": info.get("collapse"),
        "collapse_reason": info.get("collapse_reason"),
        "stable": info.get("stable"),
        "pick_attempts": info.get("pick_attempts"),
        "reward": rec.reward,
        "outcome": outcome,
        "timings": info.get("timings"),
        "policy_s": policy_s,
        "step_s": rec.seconds,
        "frame": info.get("frame_path"),
        "error": info.get("error") or info.get("perception_error"),
    }


def measured_offset(info: dict[str, object]) -> float | None:
    """The placement offset of a step if the camera measured it on a moving cell, else ``None``."""
    if info.get("offset") is None or info.get("collapse") or info.get("observed_source") != "camera":
        return None
    if info.get("detected") is None:  # the new block's marker was missed: it keeps its commanded pose
        return None
    return float(info["offset"])


def _collapse_kind(info: dict[str, object]) -> str:
    """Why an episode ended as a collapse.

    ``fell``: the camera saw blocks move; ``unstable``: nothing moved, but the observed structure fails the
    backend's stability check; ``env_check``: the backend saw nothing wrong, only the env's check of the
    observed state failed (noise left a block out of bounds, too close to an obstacle, or, with a contact
    inset, too near its tipping limit).
    """
    if info.get("moved"):
        return "fell"
    return "unstable" if info.get("collapse") else "env_check"


#: A planner's counters that the summary reports per task (:class:`bbrl.planners.BeamPolicy`).
PLANNER_COUNTERS = ("robust_replans", "falling_plans", "stored_plans")


def summarize_deploy(results: list[EpisodeResult], replans: list[int | None] | None = None,
                     no_plans: list[list[int] | None] | None = None,
                     counters: list[dict[str, int] | None] | None = None) -> dict[str, object]:  # fmt: skip
    """Per task: trials, successes, outcomes, mean/max placement offset (block units = normalised by block size).

    ``replans``: per episode, how many plans a planner made (the first one included): it plans again whenever
    the observed state leaves its plan.
    ``no_plans``: per episode, the observed block counts at which the planner found no plan reaching the
    targets (it then fell back to the best immediate reward); listed per task as ``no_plan_at_blocks``.
    ``counters``: per episode, the planner's :data:`PLANNER_COUNTERS` in it (summed per task and in the totals).
    ``collapse_kinds``: per episode that ended in a collapse, see :func:`_collapse_kind`.
    """
    per_task: dict[str, dict[str, object]] = {}
    all_offsets: list[float] = []
    for k, r in enumerate(results):
        e = per_task.setdefault(r.task, {"trials": 0, "successes": 0, "outcomes": [], "blocks": [], "collapses": 0,
                                         "missed_markers": 0, "collapse_kinds": [], "replans": [],
                                         "no_plan_at_blocks": [], "_offsets": [],
                                         **{c: 0 for c in PLANNER_COUNTERS}})  # fmt: skip
        if replans is not None and replans[k] is not None:
            e["replans"].append(replans[k])
        if no_plans is not None and no_plans[k] is not None:
            e["no_plan_at_blocks"].extend(no_plans[k])
        if counters is not None and counters[k] is not None:
            for c in PLANNER_COUNTERS:
                e[c] += int(counters[k].get(c, 0))
        e["trials"] += 1
        e["successes"] += int(r.solved)
        e["outcomes"].append(r.outcome)
        e["blocks"].append(r.n_blocks)
        e["collapses"] += sum(bool(s.info.get("collapse")) for s in r.steps)
        if r.outcome == "collapse":
            e["collapse_kinds"].append(_collapse_kind(r.steps[-1].info if r.steps else {}))
        e["missed_markers"] += sum(len(s.info.get("missed") or ()) for s in r.steps)
        offs = [o for o in (measured_offset(s.info) for s in r.steps) if o is not None]
        e["_offsets"].extend(offs)
        all_offsets.extend(offs)
    for e in per_task.values():
        offs = e.pop("_offsets")
        e["n_offsets"] = len(offs)
        e["avg_offset"] = round(float(np.mean(offs)), 4) if offs else None
        e["max_offset"] = round(float(np.max(offs)), 4) if offs else None
        e["solved_any"] = e["successes"] > 0
    outcomes = [o for e in per_task.values() for o in e["outcomes"]]
    return {
        "tasks": per_task,
        "totals": {
            "tasks": len(per_task),
            "tasks_solved": sum(e["solved_any"] for e in per_task.values()),
            "trials": sum(e["trials"] for e in per_task.values()),
            "successes": sum(e["successes"] for e in per_task.values()),
            "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
            "no_plan": sum(len(e["no_plan_at_blocks"]) for e in per_task.values()),
            **{c: sum(e[c] for e in per_task.values()) for c in PLANNER_COUNTERS},
            "n_offsets": len(all_offsets),
            "avg_offset": round(float(np.mean(all_offsets)), 4) if all_offsets else None,
            "max_offset": round(float(np.max(all_offsets)), 4) if all_offsets else None,
        },
    }


def _settings(cfg: DictConfig) -> dict[str, object]:
    robot = cfg.get("robot")
    driver = OmegaConf.to_container(robot.driver, resolve=True) if robot is not None and "driver" in robot else None
    return {
        "policy": cfg.policy,
        "env": cfg.env.name,
        "seed": int(cfg.seed),
        "trials": int(cfg.trials),
        "beam_width": int(cfg.beam_width),
        "plan_tolerance": float(cfg.plan_tolerance),
        "plan_angle_tolerance_deg": float(cfg.plan_angle_tolerance_deg),
        "physics": OmegaConf.to_container(cfg.env.physics, resolve=True),
        "driver": driver,
    }


def _run_one(env: AssemblyEnv, policy: _TimedPolicy, i: int, task: Task, trial: int, cfg: DictConfig,
             run_dir: Path, steps_file: TextIO
             ) -> tuple[EpisodeResult, int | None, list[int] | None, dict[str, int] | None]:  # fmt: skip
    """One episode, the planner's replans in it, the observed block counts where it found no plan, its counters.

    (``None`` for each the policy does not keep: it is not a planner.)

    An exception ends the episode with outcome ``error`` and one more JSONL line; the lines before it stay.
    """
    done: list[StepRecord] = []
    n_blocks = 0  # the observed blocks after the last finished step (an exception leaves them as they were)
    replans = getattr(policy.policy, "replans", None)
    no_plan_before = len(getattr(policy.policy, "no_plan_states", ()))
    counted = [c for c in PLANNER_COUNTERS if hasattr(policy.policy, c)]
    counts_before = {c: int(getattr(policy.policy, c)) for c in counted}

    def on_step(rec: StepRecord, td: TensorDictBase) -> None:
        nonlocal n_blocks
        done.append(rec)
        n_blocks = int(td.get(("next", "n_blocks")).reshape(-1)[0])
        outcome = OUTCOMES[int(td.get(("next", "outcome")).reshape(-1)[0])]
        steps_file.write(json.dumps(_step_line(task.name, trial, rec, outcome, policy.last_s), default=float) + "\n")
        steps_file.flush()  # nothing is lost if the run is interrupted

    t0 = time.perf_counter()
    path = recording_path(run_dir / "recordings", task.name, trial) if cfg.record else None
    try:
        r = run_episode(env, policy, i, record_to=path, recording_id=f"deploy-{task.name}-{trial}", on_step=on_step,
                        max_steps=cfg.max_steps)  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - hardware faults (RWS timeouts, camera errors) end the episode, not the run
        log.exception("%s trial %d: episode ended by %s", task.name, trial, type(exc).__name__)
        line = {"task": task.name, "trial": trial, "step": len(done), "outcome": ERROR,
                "error_type": type(exc).__name__, "error": str(exc)}  # fmt: skip
        steps_file.write(json.dumps(line) + "\n")
        steps_file.flush()
        r = EpisodeResult(task.name, i, False, n_blocks, sum(s.reward for s in done), 0.0, ERROR, done,
                          time.perf_counter() - t0)  # fmt: skip
    no_plan = getattr(policy.policy, "no_plan_states", None)
    counts = {c: int(getattr(policy.policy, c)) - counts_before[c] for c in counted} if counted else None
    return (r, None if replans is None else policy.policy.replans - replans,
            None if no_plan is None else [n for _, n in no_plan[no_plan_before:]], counts)  # fmt: skip


def deploy_env(cfg: DictConfig, tasks: list[Task], run_dir: Path) -> AssemblyEnv:
    """The env a deploy config describes; a robot backend saves its camera frames under ``run_dir/frames``."""
    if cfg.env.name != "robot":
        return config.env_from(cfg, tasks)
    return config.env_from(cfg, tasks, frames_dir=str(run_dir / "frames") if cfg.frames else None)


def deploy(cfg: DictConfig, run_dir: Path, env: AssemblyEnv | None = None) -> dict[str, object]:
    """Run every task ``cfg.trials`` times in the closed loop; write the step log, recordings and summary.

    Args:
        cfg: A deploy config (``conf/deploy.yaml``).
        run_dir: Where the step log, frames, recordings and summary go.
        env: The env to run (default: :func:`deploy_env` of ``cfg``); it is closed at the end.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    env = env if env is not None else deploy_env(cfg, config.tasks_from(cfg.tasks), run_dir)
    tasks = env.tasks
    policy = _TimedPolicy(policy_from(cfg, tasks, env.physics))
    results: list[EpisodeResult] = []
    replans: list[int | None] = []
    no_plans: list[list[int] | None] = []
    counters: list[dict[str, int] | None] = []
    summary: dict[str, object] = {}
    try:
        with (
            open(run_dir / "steps.jsonl", "w", encoding="utf-8") as steps_file,
            progress_bar(int(cfg.trials) * len(tasks), f"deploy {cfg.policy}", enabled=bool(cfg.progress)) as bar,
        ):
            for trial in range(int(cfg.trials)):
                for i, task in enumerate(tasks):
                    r, n_replans, no_plan, counts = _run_one(env, policy, i, task, trial, cfg, run_dir, steps_file)
                    results.append(r)
                    replans.append(n_replans)
                    no_plans.append(no_plan)
                    counters.append(counts)
                    log.info("%s trial %d: %s in %d blocks (%s)", task.name, trial,
                             "solved" if r.solved else "failed", r.n_blocks, r.outcome)  # fmt: skip
                    bar.update()
                    bar.set_postfix_str(f"solved {sum(x.solved for x in results)}/{len(results)}")
    finally:  # also on KeyboardInterrupt: the finished episodes are summarised
        env.close()
        summary = {**summarize_deploy(results, replans, no_plans, counters), "settings": _settings(cfg)}
        (run_dir / "deploy_summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return summary


def summary_table(summary: dict[str, object]) -> str:
    """The per-task table (the paper's Table 1 layout) and the totals line."""
    lines = [f"{'task':22s} {'S':>7s} {'avg':>6s} {'max':>6s}  outcomes"]
    for name, e in summary["tasks"].items():
        avg = "-" if e["avg_offset"] is None else f"{e['avg_offset']:.3f}"
        mx = "-" if e["max_offset"] is None else f"{e['max_offset']:.3f}"
        lines.append(f"{name:22s} {e['successes']:>3d}/{e['trials']:<3d} {avg:>6s} {mx:>6s}  {','.join(e['outcomes'])}")
    tot = summary["totals"]
    lines.append(f"solved {tot['tasks_solved']}/{tot['tasks']} tasks ({tot['successes']}/{tot['trials']} trials)")
    return "\n".join(lines)


@hydra.main(config_path="../conf", config_name="deploy", version_base="1.3")
def main(cfg: DictConfig) -> None:
    print(summary_table(deploy(cfg, Path(HydraConfig.get().runtime.output_dir))))


if __name__ == "__main__":
    main()
