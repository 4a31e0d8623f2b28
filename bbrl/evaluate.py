"""Evaluate a policy on task sets: ``python -m bbrl.evaluate policy=random|greedy|beam|checkpoint tasks=all``.

Arbitrary task files: ``tasks=files tasks.files=[a.yaml,b.yaml]``; exact variants of the tasks
(generalisation): ``tasks.transform=mirror|shift+1|shift-1`` (:mod:`bbrl.variants`); a trained
policy: ``policy=checkpoint checkpoint=outputs/reference/paper_protocol/seed0/policy.pt`` (a
``policy.pt``, a training checkpoint or a run directory); Rerun recordings of every episode next
to ``eval.json``: ``record=true``. Every setting is in ``conf/evaluate.yaml``; a progress bar
counts the episodes when stderr is a terminal. Every solved episode is also replayed in the
rigid-body engine (``stands``: its blocks, placed as executed, stand at every step). Writes
``eval.json`` in the run directory::

    {"tasks": [{"task", "solved", "stands", "n_blocks", "return", "outcome", "placements": [...]}, ...],
     "summary": {"solved": N, "solved_standing": S, "total": M, ...}}

prints a table and ends with the line ``solved N/M, of which S stand in the engine ...``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig
from tensordict.nn import TensorDictModuleBase

from bbrl import config
from bbrl.assembly import Physics
from bbrl.features import FeatureSpec
from bbrl.nets import resolve_bf16
from bbrl.planners import BeamPolicy, GreedyPolicy, RandomPolicy
from bbrl.progress import progress_bar
from bbrl.rollout import EpisodeResult, recording_path, result_table, run_episode, summarize
from bbrl.tasks import Task

log = logging.getLogger(__name__)
config.register()

POLICIES = ("random", "greedy", "beam", "checkpoint")


def make_policy(
    name: str,
    tasks: list[Task],
    physics: Physics,
    *,
    seed: int,
    beam_width: int,
    plan_tolerance: float,
    plan_angle_tolerance_deg: float,
    plan_noise_draws: int,
    plan_noise_fraction: float,
    plan_stored_fallback: bool,
    checkpoint: str | None,
    device: str,
    feature_spec: FeatureSpec | None = None,
    checkpoint_bf16: bool | None = None,
) -> TensorDictModuleBase:
    """A policy by name, built with every setting it takes.

    Args:
        name: ``random``, ``greedy``, ``beam`` or ``checkpoint`` (a trained successor-feature policy).
        tasks: The env's tasks (the beam planner plans on them).
        physics: The env's physics (the beam planner's model).
        seed: The random policy's seed.
        beam_width: The beam planner's width.
        plan_tolerance: The beam planner keeps its plan while every observed block is this close to it.
        plan_angle_tolerance_deg: ... and turned by at most this much.
        plan_noise_draws: The beam planner's closed-loop noisy engine replays a plan must survive (0: none).
        plan_noise_fraction: ... in at least this fraction of them.
        plan_stored_fallback: The beam planner may take a benchmark task's stored solution as the last resort
            when no searched plan passes that check (:class:`bbrl.planners.BeamPolicy`, ``known_plans``).
        checkpoint: A policy file (``policy.pt``), a training checkpoint or a run directory (``checkpoint`` only).
        device: Where the trained network runs (``checkpoint`` only).
        feature_spec: The env's features; a trained policy with other features is refused (``checkpoint`` only).
        checkpoint_bf16: The trained network's precision: bf16 (``True``), fp32 (``False``), or as it was
            trained (``None``; ``checkpoint`` only, :func:`bbrl.policy.load_policy`).
    """
    if name == "random":
        return RandomPolicy(seed)
    if name == "greedy":
        return GreedyPolicy()
    if name == "beam":
        return BeamPolicy(tasks, physics, width=beam_width, plan_tolerance=plan_tolerance,
                          plan_angle_tolerance_deg=plan_angle_tolerance_deg, noise_draws=plan_noise_draws,
                          noise_fraction=plan_noise_fraction,
                          known_plans=None if plan_stored_fallback else {})  # fmt: skip
    if name == "checkpoint":
        if not checkpoint:
            raise ValueError("policy=checkpoint needs checkpoint=PATH (a .pt file or a training run directory)")
        from bbrl.policy import load_policy

        return load_policy(checkpoint, device=device, feature_spec=feature_spec, bf16=checkpoint_bf16)
    raise ValueError(f"policy must be one of {POLICIES}, got {name!r}")


def policy_from(cfg: DictConfig, tasks: list[Task], physics: Physics) -> TensorDictModuleBase:
    """The policy an evaluate or deploy config describes (:func:`make_policy` with its settings)."""
    return make_policy(str(cfg.policy), tasks, physics, seed=int(cfg.seed), beam_width=int(cfg.beam_width),
                       plan_tolerance=float(cfg.plan_tolerance),
                       plan_angle_tolerance_deg=float(cfg.plan_angle_tolerance_deg),
                       plan_noise_draws=int(cfg.plan_noise_draws), plan_noise_fraction=float(cfg.plan_noise_fraction),
                       plan_stored_fallback=bool(cfg.plan_stored_fallback), checkpoint=cfg.checkpoint,
                       device=str(cfg.device), feature_spec=config.features_from(cfg.features),
                       checkpoint_bf16=checkpoint_precision(cfg.checkpoint_bf16))  # fmt: skip


def checkpoint_precision(setting: object) -> bool | None:
    """``checkpoint_bf16`` as :func:`make_policy` takes it.

    ``trained`` → ``None`` (the training run's precision), else ``auto | true | false``
    (:func:`bbrl.nets.resolve_bf16`: ``auto`` is bf16 where this CPU computes it natively).
    """
    word = setting.strip().lower() if isinstance(setting, str) else setting
    if word == "trained":
        return None
    if isinstance(word, bool) or word in ("auto", "true", "false"):
        return resolve_bf16(setting)
    raise ValueError(f"checkpoint_bf16 must be trained, auto, true or false, got {setting!r}")


def evaluate(cfg: DictConfig, run_dir: Path) -> dict[str, object]:
    """Run every task (``cfg.trials`` times) and write ``eval.json`` into ``run_dir``."""
    env = config.env_from(cfg)
    tasks = env.tasks
    policy = policy_from(cfg, tasks, env.physics)
    results: list[EpisodeResult] = []
    entries = []
    with progress_bar(int(cfg.trials) * len(tasks), f"evaluate {cfg.policy}", enabled=bool(cfg.progress)) as bar:
        for trial in range(int(cfg.trials)):
            for i, task in enumerate(tasks):
                path = recording_path(run_dir / "recordings", task.name, trial) if cfg.record else None
                r = run_episode(env, policy, i, max_steps=cfg.max_steps, record_to=path,
                                recording_id=f"{cfg.policy}-{task.name}-{trial}")  # fmt: skip
                results.append(r)
                entries.append({**r.as_dict(), "trial": trial})
                log.info("%s trial %d: solved=%s blocks=%d outcome=%s", task.name, trial, r.solved, r.n_blocks,
                         r.outcome)  # fmt: skip
                bar.update()
                bar.set_postfix_str(f"solved {sum(x.solved for x in results)}/{len(results)}")
    env.close()
    engine = instantiate(cfg.engine)
    standing = [r.stands(engine) for r in results]
    for e, st in zip(entries, standing, strict=True):
        e["stands"] = st
    summary = {**summarize(results), "solved_standing": sum(standing), "policy": cfg.policy,
               "trials": int(cfg.trials), "tasks_transform": str(cfg.tasks.transform)}  # fmt: skip
    net = getattr(policy, "net", None)
    if cfg.policy == "checkpoint" and net is not None:
        summary["bf16"] = bool(net.bf16)  # the precision the trained network ran in (checkpoint_bf16)
    out = {"tasks": entries, "summary": summary}
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "eval.json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    print(result_table(results))
    print(f"solved {summary['solved']}/{summary['total']}, of which {summary['solved_standing']} stand in the engine "
          "at every step (placed as executed)")  # fmt: skip
    return out


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    evaluate(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
