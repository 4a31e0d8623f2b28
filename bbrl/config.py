"""The Hydra layer: structured-config schema and the few cfg → plain-object conversions.

Only entry points (``bbrl.train``, ``bbrl.evaluate``, ``bbrl.deploy``) use this module;
everything they build takes plain arguments. The schema is registered in Hydra's
ConfigStore, so ``seed=abc`` or a misspelled key fails at start-up with Hydra's message
naming the key, not deep inside a run.

The YAML under ``conf/`` is the one source of every value: the schema's fields have no
defaults (``MISSING``), so a value that no YAML file sets fails at start-up, and a YAML key
without a schema field is a typo (``tests/test_config.py`` composes every group option).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig

from bbrl.assembly import Physics
from bbrl.backend import Backend
from bbrl.features import FeatureSpec
from bbrl.placements import ActionSet
from bbrl.stability import ContactModel
from bbrl.tasks import Task, TaskError, benchmark_tasks, load_known_solutions, load_tasks

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from bbrl.env import AssemblyEnv

REPO_ROOT = Path(__file__).resolve().parent.parent
CONF_DIR = REPO_ROOT / "conf"


@dataclass
class PhysicsConfig:
    """``env.physics`` (``conf/physics/*.yaml``): every value comes from the YAML."""

    name: str = MISSING
    mu: float = MISSING
    side_mu: float = MISSING
    side_normal_z: float = MISSING
    tol: float = MISSING
    penetration: float | None = MISSING  # null: tol
    clearance: float | None = MISSING  # null: tol
    angle_tol_deg: float = MISSING
    inset: float = MISSING
    min_margin: float = MISSING
    offsets: list[float] = MISSING
    floor_step: float = MISSING


@dataclass
class EnvConfig:
    """``conf/env/*.yaml``: which backend places the blocks, its physics and the candidate slots."""

    name: str = MISSING
    backend: Any = MISSING  # a ``_target_`` node: bbrl.backend.SimBackend or robot.backend.RobotBackend
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    k_max: int = MISSING


@dataclass
class FeaturesConfig:
    """``conf/features/*.yaml``: the image features (:class:`bbrl.features.FeatureSpec`)."""

    size: int = MISSING
    sigma: float = MISSING
    cost: float = MISSING
    target_radius_px: int = MISSING
    target_channel: str = MISSING
    reach_bonus: float = MISSING
    reach_at: str = MISSING  # block | target: where phi's reach channel puts a block's reach mass


@dataclass
class TasksConfig:
    """``conf/tasks/*.yaml``: ``kind`` "benchmark" (all, or the subset ``names``) or "files"."""

    kind: str = MISSING
    names: list[str] | None = MISSING
    files: list[str] = MISSING
    transform: str = MISSING  # none | mirror | shift+1 | shift-1 (bbrl.variants)


@dataclass
class AgentConfig:
    """``conf/agent/*.yaml``: the successor-feature DQN of Algorithm 1 (the YAML explains each value)."""

    widths: list[int] = MISSING
    residual: bool = MISSING
    reach_support_radius: float = MISSING
    gamma: float = MISSING
    lr: float = MISSING
    lr_end: float = MISSING
    batch_size: int = MISSING
    episodes: int = MISSING
    n_policy_iter: int = MISSING
    n_optim_iter: int = MISSING
    working_set: int = MISSING
    target_eval: str = MISSING
    q_loss_weight: float = MISSING
    reach_count_weight: float = MISSING
    n_step: int = MISSING
    dead_end_cost: bool = MISSING
    epsilon_start: float = MISSING
    epsilon_end: float = MISSING
    epsilon_decay_episodes: int = MISSING
    hindsight: bool = MISSING
    store_greedy: bool = MISSING
    restarts: int = MISSING
    restart_keep: int = MISSING
    guided_width: int = MISSING  # > 0: tasks the last greedy pass failed get a beam search guided by the learned Q
    solution_replays: int = MISSING  # > 0: a failed task's best own standing solution stored again per episode
    demo_episodes: int = MISSING  # > 0: the stored solutions stored as off-policy data in the first N episodes
    return_bound: bool = MISSING
    bf16: Any = MISSING  # auto | true | false (bbrl.nets.resolve_bf16)
    grad_clip: float = MISSING
    candidate_chunk: int = MISSING


@dataclass
class BufferConfig:
    """``conf/buffer/*.yaml``: the replay buffer."""

    capacity: int = MISSING
    priority_alpha: float = MISSING  # 0: uniform draws; > 0: prioritised by the error in Q units (bbrl/replay.py)
    priority_beta: float = MISSING  # importance-weight exponent of prioritised draws
    priority_eps: float = MISSING  # added to every priority, so every transition can be drawn


@dataclass
class LoggerConfig:
    """``conf/logger/*.yaml``: the metrics logger, Rerun recordings, progress bars."""

    backend: str = MISSING  # "csv" or "tensorboard"
    record: str = MISSING  # Rerun recordings: "none", "final" (final evaluation), "every", "every_n" (+ rollouts)
    record_every: int = MISSING
    progress: bool = MISSING  # progress bars (shown only when stderr is a terminal)


@dataclass
class DebugConfig:
    """``conf/debug/*.yaml``: the name of the debug profile in use."""

    profile: str = MISSING


@dataclass
class TrainConfig:
    """``conf/config.yaml``: ``python -m bbrl.train``."""

    env: EnvConfig = field(default_factory=EnvConfig)
    tasks: TasksConfig = field(default_factory=TasksConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    debug: DebugConfig = field(default_factory=DebugConfig)
    robot: Any = MISSING  # conf/robot/*.yaml, read only by env=robot
    engine: Any = MISSING  # conf/engine/*.yaml: rigid-body engine settings (bbrl.world.EngineSettings)
    seed: int = MISSING
    device: str = MISSING
    torch_threads: int | None = MISSING  # intra-op threads (None: torch's default)
    resume: str | None = MISSING
    stop_after_episode: int | None = MISSING  # end the run after this episode (used to test resume)


@dataclass
class EvalConfig:
    """``conf/evaluate.yaml``: ``python -m bbrl.evaluate``."""

    env: EnvConfig = field(default_factory=EnvConfig)
    tasks: TasksConfig = field(default_factory=TasksConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    robot: Any = MISSING
    engine: Any = MISSING  # conf/engine/*.yaml: rigid-body engine settings (bbrl.world.EngineSettings)
    policy: str = MISSING  # random | greedy | beam | checkpoint
    checkpoint: str | None = MISSING
    checkpoint_bf16: Any = MISSING  # trained | auto | true | false (bbrl.evaluate.checkpoint_precision)
    record: bool = MISSING
    seed: int = MISSING
    beam_width: int = MISSING
    plan_tolerance: float = MISSING  # a planner keeps its plan while every block is this close to it
    plan_angle_tolerance_deg: float = MISSING  # ... and turned by at most this much (degrees)
    plan_noise_draws: int = MISSING  # beam: closed-loop noisy engine replays a plan must survive (0: none)
    plan_noise_fraction: float = MISSING  # beam: ... in at least this fraction of them
    plan_stored_fallback: bool = MISSING  # beam: a benchmark task's stored solution as the last resort
    progress: bool = MISSING  # a progress bar over the episodes (shown only when stderr is a terminal)
    device: str = MISSING
    trials: int = MISSING
    max_steps: int | None = MISSING


@dataclass
class DeployConfig(EvalConfig):
    """``conf/deploy.yaml``: ``python -m bbrl.deploy``."""

    frames: bool = MISSING  # save the camera frames under RUN_DIR/frames


def register() -> None:
    """Register the schemas (``train_schema``, ``eval_schema``, ``deploy_schema``) with Hydra's ConfigStore."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="eval_schema", node=EvalConfig)
    cs.store(name="deploy_schema", node=DeployConfig)


def tasks_from(cfg: DictConfig | TasksConfig) -> list[Task]:
    """The task list a config selects (benchmark, a named subset of it, or task files).

    Raises:
        TaskError: An unknown benchmark name, an unknown ``kind``, or an invalid task file.
    """
    if cfg.kind == "benchmark":
        try:
            tasks = benchmark_tasks(list(cfg.names) if cfg.names else None)
        except TaskError as exc:
            raise TaskError(f"tasks.names: {exc}") from None
    elif cfg.kind == "files":
        if not cfg.files:
            raise TaskError("tasks=files needs tasks.files=[a.yaml,b.yaml]")
        tasks = load_tasks([Path(f) for f in cfg.files])
    else:
        raise TaskError(f"tasks.kind: expected 'benchmark' or 'files', got {cfg.kind!r}")
    transform = str(cfg.transform)
    if transform == "none":
        return tasks
    from bbrl.variants import variants

    solutions = load_known_solutions() if cfg.kind == "benchmark" else None
    out, dropped = variants(tasks, transform, solutions)
    for why in dropped:
        log.warning("tasks.transform=%s: %s (not evaluated)", transform, why)
    if not out:
        raise TaskError(f"tasks.transform={transform}: no selected task has that variant ({'; '.join(dropped)})")
    return out


def contact_from(cfg: DictConfig | PhysicsConfig) -> ContactModel:
    """The :class:`~bbrl.stability.ContactModel` of an ``env.physics`` config."""
    return ContactModel(mu=cfg.mu, side_mu=cfg.side_mu, side_normal_z=cfg.side_normal_z, tol=cfg.tol,
                        angle_tol_deg=cfg.angle_tol_deg, inset=cfg.inset, min_margin=cfg.min_margin,
                        penetration=cfg.penetration, clearance=cfg.clearance)  # fmt: skip


def physics_from(cfg: DictConfig | PhysicsConfig) -> Physics:
    return Physics(
        actions=ActionSet(offsets=tuple(float(o) for o in cfg.offsets), floor_step=float(cfg.floor_step)),
        contact=contact_from(cfg),
    )


def physics_preset(name: str) -> Physics:
    """The :class:`Physics` of ``conf/physics/NAME.yaml`` alone (for commands that do not compose a config)."""
    from omegaconf import OmegaConf

    path = CONF_DIR / "physics" / f"{name}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in (CONF_DIR / "physics").glob("*.yaml"))
        raise ValueError(f"unknown physics {name!r}: no {path} (known: {known})")
    return physics_from(OmegaConf.load(path))


def features_from(cfg: DictConfig | FeaturesConfig) -> FeatureSpec:
    """The :class:`~bbrl.features.FeatureSpec` of a ``features`` config."""
    return FeatureSpec(size=int(cfg.size), sigma=float(cfg.sigma), cost=float(cfg.cost),
                       target_radius_px=int(cfg.target_radius_px), target_channel=str(cfg.target_channel),
                       reach_bonus=float(cfg.reach_bonus), reach_at=str(cfg.reach_at))  # fmt: skip


def backend_from(cfg: DictConfig, **overrides: Any) -> Backend:
    """Instantiate ``cfg.env.backend`` (``_target_``); the robot backend lives in the ``robot`` package.

    Args:
        cfg: A config with an ``env.backend`` node.
        **overrides: Constructor arguments that replace the config's (``frames_dir=...`` for a deploy run
            directory); the config itself is not changed.
    """
    from hydra.utils import instantiate

    return instantiate(cfg.env.backend, _convert_="all", **overrides)


def env_from(cfg: DictConfig, tasks: list[Task] | None = None, **backend_overrides: Any) -> AssemblyEnv:
    """The :class:`bbrl.env.AssemblyEnv` a config describes (its tasks unless ``tasks`` is given).

    ``backend_overrides`` go to :func:`backend_from`.
    """
    from bbrl.env import AssemblyEnv

    return AssemblyEnv(
        tasks if tasks is not None else tasks_from(cfg.tasks),
        backend=backend_from(cfg, **backend_overrides),
        physics=physics_from(cfg.env.physics),
        feature_spec=features_from(cfg.features),
        k_max=int(cfg.env.k_max),
        seed=int(cfg.seed),
    )
