"""What a training run leaves in its directory, written as it goes so that nothing is lost on a kill.

::

    RUN_DIR/
      .hydra/                    Hydra's config.yaml, overrides.yaml (when run through Hydra)
      config_resolved.yaml       the resolved config
      meta.json                  git commit and dirty flag, package versions, seed, command, host, CPU (native bf16?)
      metrics.csv                one row per episode (train/*, loss/*, perf/*), rewritten each episode
      records.csv                one row per (episode, task, kind): greedy pass, exploring rollout,
                                 rollout restarted from an archived prefix (restart: agent.restarts),
                                 stored solution (demo: agent.demo_episodes), guided search's plan
                                 (guided: agent.guided_width), own solution rebuilt (replay:
                                 agent.solution_replays);
                                 solved, stands (solved and standing in the engine, placed exactly),
                                 blocks, return, outcome
      logs/                      torchrl logger output (CSV scalars, or TensorBoard events)
      checkpoints/last.pt        everything needed to resume (written atomically after every episode)
      policy.pt                  the final network with its features, no buffer (bbrl.policy.save_policy)
      recordings/*.rrd           Rerun recordings of evaluation episodes
      eval.json                  the final greedy evaluation (bbrl.evaluate's format)
      statistics.png             solved tasks, mean return, mean blocks against episode
      summary.json               the run's headline numbers
"""

from __future__ import annotations

import csv
import json
import os
import platform
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import torch

from bbrl.config import REPO_ROOT
from bbrl.nets import native_bf16

PACKAGES = ("torch", "torchrl", "tensordict", "hydra-core", "numpy", "scipy", "shapely", "clarabel", "cvxpy",
            "rerun-sdk", "opencv-python-headless")  # fmt: skip
RECORD_FIELDS = ("episode", "kind", "task", "solved", "stands", "n_blocks", "return", "outcome")


def git_state(root: Path = REPO_ROOT) -> dict[str, object]:
    """Commit hash and whether the work tree has uncommitted changes (``None`` outside a git checkout)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        status = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return {"commit": None, "dirty": None}
    if commit.returncode != 0:
        return {"commit": None, "dirty": None}
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


def atomic_torch_save(obj: object, path: Path) -> None:
    """``torch.save`` to a temporary file, then rename: a kill never leaves a half-written checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _truncate_scalar_csvs(directory: Path, last_step: int) -> None:
    """Drop torchrl CSV-logger rows logged after ``last_step`` (episodes re-run after a resume)."""
    for f in directory.rglob("*.csv"):
        lines = f.read_text().splitlines()
        keep = [ln for ln in lines if ln and int(float(ln.split(",", 1)[0])) <= last_step]
        f.write_text("".join(f"{ln}\n" for ln in keep))


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else ``platform.processor()``), for comparing wall clocks."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


class RunTracker:
    """Metadata, per-episode metrics and per-task records of one training run."""

    def __init__(self, run_dir: Path, config_yaml: str, seed: int, logger_backend: str = "csv",
                 resumed_from_episode: int | None = None) -> None:  # fmt: skip
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.metrics: list[dict[str, float]] = []
        self.records: list[dict[str, object]] = []
        (self.run_dir / "config_resolved.yaml").write_text(config_yaml, encoding="utf-8")
        meta = {
            "git": git_state(),
            "packages": package_versions(),
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "host": socket.gethostname(),
            "cpu": cpu_model(),
            "cpu_native_bf16": native_bf16(),  # what agent.bf16=auto resolves to on this machine
            "seed": seed,
            "command": " ".join(sys.argv),
            "torch_threads": torch.get_num_threads(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        overrides = self.run_dir / ".hydra" / "overrides.yaml"
        if overrides.exists():
            meta["overrides"] = overrides.read_text(encoding="utf-8").splitlines()
        name = "meta.json" if resumed_from_episode is None else f"meta_resume_ep{resumed_from_episode}.json"
        (self.run_dir / name).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
        logs = self.run_dir / "logs"
        if resumed_from_episode is not None and logs.exists():
            _truncate_scalar_csvs(logs, resumed_from_episode)
        from torchrl.record.loggers import get_logger

        self.logger = get_logger(logger_backend, logger_name=str(self.run_dir), experiment_name="logs")

    def restore(self, metrics: list[dict[str, float]], records: list[dict[str, object]]) -> None:
        """Continue from a checkpoint's history (rows after it, from a killed episode, are dropped)."""
        self.metrics = list(metrics)
        self.records = list(records)
        self._write_tables()

    def log_episode(self, row: dict[str, float], records: list[dict[str, object]]) -> None:
        self.metrics.append(row)
        self.records.extend(records)
        step = int(row["episode"])
        self.logger.log_metrics({k: v for k, v in row.items() if k != "episode" and v is not None}, step=step)
        self._write_tables()

    def _write_tables(self) -> None:
        if self.metrics:
            fields = list(dict.fromkeys(k for row in self.metrics for k in row))  # every key, first-seen order
            with open(self.run_dir / "metrics.csv", "w", newline="", encoding="utf-8") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows(self.metrics)
        with open(self.run_dir / "records.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=RECORD_FIELDS)
            w.writeheader()
            w.writerows(self.records)

    def finish(self, summary: dict[str, object]) -> None:
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
        if self.metrics:
            from bbrl.plots import training_statistics

            training_statistics(self.metrics, self.run_dir / "statistics.png")
