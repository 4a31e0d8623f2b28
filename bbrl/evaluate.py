"""Evaluate a policy on task sets: ``python -m bbrl.evaluate policy=random|greedy|beam|checkpoint tasks=all``.

Arbitrary task files: ``tasks=files tasks.files=[a.yaml,b.yaml]``; a trained policy:
``policy=checkpoint checkpoint=outputs/.../checkpoints/last.pt``; Rerun recordings of every
episode next to ``eval.json``: ``record=true``. Writes ``eval.json`` in the run directory::

    {"tasks": [{"task", "solved", "n_blocks", "return", "outcome", "placements": [...]}, ...],
     "summary": {"solved": N, "total": M, ...}}

prints a table and ends with the line ``solved N/M``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from bbrl import config
from bbrl.assembly import Physics
from bbrl.env import AssemblyEnv
from bbrl.planners import BeamPolicy, GreedyPolicy, RandomPolicy
from bbrl.rollout import EpisodeResult, recording_path, result_table, run_episode, summarize
from bbrl.tasks import Task

log = logging.getLogger(__name__)
config.register()

POLICIES = ("random", "greedy", "beam", "checkpoint")


def make_policy(
    name: str, tasks: list[Task], physics: Physics, seed: int, beam_width: int, checkpoint: str | None, device: str
):
    """A policy by name; ``checkpoint`` loads a trained successor-feature policy."""
    if name == "random":
        return RandomPolicy(seed)
    if name == "greedy":
        return GreedyPolicy()
    if name == "beam":
        return BeamPolicy(tasks, physics, width=beam_width)
    if name == "checkpoint":
        if not checkpoint:
            raise ValueError("policy=checkpoint needs checkpoint=PATH (a .pt file or a training run directory)")
        from bbrl.policy import load_policy

        return load_policy(checkpoint, device=device)
    raise ValueError(f"policy must be one of {POLICIES}, got {name!r}")


def make_env(cfg: DictConfig, tasks: list[Task]) -> AssemblyEnv:
    return config.env_from(cfg, tasks)


def evaluate(cfg: DictConfig, run_dir: Path) -> dict[str, object]:
    """Run every task (``cfg.trials`` times) and write ``eval.json`` into ``run_dir``."""
    tasks = config.tasks_from(cfg.tasks)
    env = make_env(cfg, tasks)
    policy = make_policy(cfg.policy, tasks, env.physics, int(cfg.seed), int(cfg.beam_width), cfg.checkpoint, cfg.device)
    results: list[EpisodeResult] = []
    entries = []
    for trial in range(int(cfg.trials)):
        for i, task in enumerate(tasks):
            recorder = None
            if cfg.record:
                from bbrl.recording import EpisodeRecorder

                path = recording_path(run_dir / "recordings", task.name, trial)
                recorder = EpisodeRecorder(path, task, f"{cfg.policy}-{task.name}-{trial}")
            try:
                r = run_episode(env, policy, i, max_steps=cfg.max_steps, recorder=recorder)
            finally:
                if recorder is not None:
                    recorder.close()
            results.append(r)
            entries.append({**r.as_dict(), "trial": trial})
            log.info("%s trial %d: solved=%s blocks=%d outcome=%s", task.name, trial, r.solved, r.n_blocks, r.outcome)
    env.close()
    summary = {**summarize(results), "policy": cfg.policy, "trials": int(cfg.trials)}
    out = {"tasks": entries, "summary": summary}
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "eval.json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(result_table(results))
    print(f"solved {summary['solved']}/{summary['total']}")
    return out


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    evaluate(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
