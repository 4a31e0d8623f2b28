"""Why blocks fall in the simulated closed loop: replay every fallen placement of a deploy run.

``python -m robot.falls --runs outputs/closed_loop_runs --out outputs/reference/closed_loop/falls.json``
reads the run directories that ``robot.report`` leaves (``VARIANT/seedS/steps.jsonl`` and
``deploy_summary.json``). A run's true world is not in its log, but the ``SimDriver``'s noise
depends only on its seed and on how many placements came before. So each run is replayed: a
backend is built from the run's settings, seeded as the env seeds it, and given the logged
commanded poses in order. The replay must reproduce the log (every observed pose and every
``moved`` field), and the counts say whether it did.

For each step where a block fell (``moved`` not empty, as ``bbrl.deploy`` counts "fell"):

* **exact**: a copy of the driver in its state before the step, without noise, places the
  commanded pose. Does the structure stand?
* **noisy**: ``draws`` copies, reseeded 0 … draws − 1, place it with the run's noise. What
  fraction falls?
* **margin**: the RBE margin (``bbrl.stability``) of the true blocks plus the commanded block,
  with the cell's tolerances. It is ≈ 0 when the command sits on the tipping limit.
"""

from __future__ import annotations

import argparse
import copy
import inspect
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from hydra import compose, initialize_config_dir

from bbrl import config, stability
from bbrl.geometry import Block, Pose
from robot.drivers import SimDriver

log = logging.getLogger(__name__)

TIPPING_LIMIT = 0.01  #: margins below this count as "on the tipping limit"


def run_config(run_dir: Path) -> Any:
    """The deploy config of a ``robot.report`` run, rebuilt from its ``deploy_summary.json`` settings."""
    settings = json.loads((run_dir / "deploy_summary.json").read_text(encoding="utf-8"))["settings"]
    d, p = settings["driver"], settings["physics"]
    overrides = [
        "env=robot", "robot=sim", f"seed={settings['seed']}", "frames=false", "record=false",
        f"robot.driver.noise_xz={d['noise_xz']}", f"robot.driver.noise_theta_deg={d['noise_theta_deg']}",
        f"robot.driver.seed={d['seed']}", f"env.physics.contact_inset={p['contact_inset']}",
    ]  # fmt: skip
    config.register()
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="deploy", overrides=overrides)
    cfg.env.backend.frames_dir = None
    return cfg


def _place(driver: Any, cmd: Block, marker: int, seed: int | None = None, exact: bool = False) -> bool:
    """Place ``cmd`` with a copy of ``driver``; True when a block fell."""
    d = copy.deepcopy(driver)
    if exact:
        d.noise_xz, d.noise_theta_deg = 0.0, 0.0
    if seed is not None:
        d.seed(seed)
    d.pick(cmd.shape, marker)
    d.place(cmd.pose)
    return bool(d.fallen)


def analyse_run(run_dir: Path, draws: int = 40) -> dict[str, Any]:
    """Replay one deploy run; the replay check and one record per fallen step."""
    run_dir = Path(run_dir)
    cfg = run_config(run_dir)
    tasks = {t.name: t for t in config.tasks_from(cfg.tasks)}
    backend = config.backend_from(cfg)
    backend.seed(int(cfg.seed))  # as AssemblyEnv(seed=cfg.seed) seeds its backend
    driver = backend.driver
    dset = cfg.robot.driver
    mu = float(dset.get("mu", inspect.signature(SimDriver).parameters["mu"].default))  # the cell's true friction
    check = {"steps": 0, "observed_max_error": 0.0, "moved_mismatches": 0, "collapse_mismatches": 0, "errors": 0}
    falls: list[dict[str, Any]] = []
    episode, blocks = None, ()
    for row in (json.loads(line) for line in (run_dir / "steps.jsonl").read_text(encoding="utf-8").splitlines()):
        task = tasks[row["task"]]
        if (row["task"], row["trial"]) != episode:
            episode, blocks = (row["task"], row["trial"]), backend.reset(task)
        if "commanded" not in row:  # an episode that raised: nothing was executed
            check["errors"] += 1
            continue
        c, marker = row["commanded"], int(row["marker_id"])
        cmd = Block(c["shape"], Pose(float(c["x"]), float(c["z"]), float(c["theta"])))
        fell = bool(row.get("moved"))
        before = copy.deepcopy(driver) if fell else None
        ex = backend.execute(task, blocks, cmd)
        blocks = ex.blocks
        check["steps"] += 1
        o, lo = ex.info.get("observed"), row.get("observed")
        if o is not None and lo is not None:
            err = max(abs(o["x"] - lo["x"]), abs(o["z"] - lo["z"]), abs(o["theta"] - lo["theta"]))
            check["observed_max_error"] = max(check["observed_max_error"], round(float(err), 6))
        check["moved_mismatches"] += sorted(ex.info.get("moved") or []) != sorted(row.get("moved") or [])
        check["collapse_mismatches"] += bool(ex.info.get("collapse")) != bool(row.get("collapse"))
        if before is None:
            continue
        true_blocks = [p.block for p in before.world]
        result = stability.check([b.polygon for b in true_blocks] + [cmd.polygon], mu,
                                 tol=float(dset.tol), angle_tol_deg=float(dset.angle_tol_deg), margin=True)  # fmt: skip
        falls.append({
            "task": row["task"], "trial": row["trial"], "step": row["step"], "shape": cmd.shape,
            "blocks_before": len(true_blocks), "replay_fell": bool(driver.fallen),
            "exact_fell": _place(before, cmd, marker, exact=True),
            "fall_fraction": sum(_place(before, cmd, marker, seed=k) for k in range(draws)) / draws,
            "margin": round(float(result.margin), 4), "stable": bool(result.stable),
        })  # fmt: skip
    return {"replay_check": check, "falls": falls}


def summarize(falls: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts over the fallen steps of one variant."""
    if not falls:
        return {"fallen_steps": 0}
    frac = np.array([f["fall_fraction"] for f in falls])
    low = [f for f in falls if f["margin"] < TIPPING_LIMIT]
    tasks = sorted({f["task"] for f in falls})
    return {
        "fallen_steps": len(falls),
        "stand_when_placed_exactly": sum(not f["exact_fell"] for f in falls),
        "fall_fraction_min_median_max": [
            round(float(frac.min()), 3),
            round(float(np.median(frac)), 3),
            round(float(frac.max()), 3),
        ],  # fmt: skip
        "on_tipping_limit": len(low),
        "tasks": {t: sum(f["task"] == t for f in falls) for t in tasks},
        "tasks_on_tipping_limit": sorted({f["task"] for f in low}),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=Path, default=Path("outputs/closed_loop_runs"), help="VARIANT/seedS run dirs")
    ap.add_argument("--out", type=Path, default=None, help="write the per-step records and summary here (JSON)")
    ap.add_argument("--draws", type=int, default=40)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("robot.backend").setLevel(logging.ERROR)  # the replayed collapses are expected
    runs = sorted(p.parent for p in args.runs.glob("*/seed*/steps.jsonl"))
    if not runs:
        raise SystemExit(f"no run directories with steps.jsonl under {args.runs} (run python -m robot.report first)")
    per_variant: dict[str, list[dict[str, Any]]] = {}
    checks: dict[str, dict[str, Any]] = {}
    for run in runs:
        name = f"{run.parent.name}/{run.name}"
        r = analyse_run(run, args.draws)
        checks[name] = r["replay_check"]
        per_variant.setdefault(run.parent.name, []).extend({"run": name, **f} for f in r["falls"])
        print(f"{name}: {len(r['falls'])} fallen steps; replay check {r['replay_check']}", flush=True)
    summary = {v: summarize(f) for v, f in per_variant.items()}
    print(
        f"\n{'variant':16s} {'fell':>4s} {'stand exact':>11s} {'fall fraction min/med/max':>26s} {'margin<0.01':>11s}"
    )
    for v, s in summary.items():
        if s["fallen_steps"]:
            mm = "/".join(f"{x:.3f}" for x in s["fall_fraction_min_median_max"])
            print(f"{v:16s} {s['fallen_steps']:4d} {s['stand_when_placed_exactly']:11d} {mm:>26s} "
                  f"{s['on_tipping_limit']:11d}")  # fmt: skip
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"draws": args.draws, "summary": summary, "replay_check": checks,
                                        "falls": per_variant}, indent=1) + "\n", encoding="utf-8")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
