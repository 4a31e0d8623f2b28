"""The Hydra layer: structured-config schema and the few cfg → plain-object conversions.

Only entry points (``bbrl.train``, ``bbrl.evaluate``, ``bbrl.deploy``) use this module;
everything they build takes plain arguments. The schema is registered in Hydra's
ConfigStore, so ``seed=abc`` or a misspelled key fails at start-up with Hydra's message
naming the key, not deep inside a run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from bbrl.assembly import Physics
from bbrl.features import FeatureSpec
from bbrl.placements import ActionSet
from bbrl.tasks import Task, TaskError, benchmark, load_tasks

REPO_ROOT = Path(__file__).resolve().parent.parent
CONF_DIR = REPO_ROOT / "conf"


@dataclass
class PhysicsConfig:
    mu: float = 0.8
    tol: float = 1e-6
    angle_tol_deg: float = 0.1
    offsets: list[float] = field(default_factory=lambda: [-1.0, -0.5, 0.0, 0.5, 1.0])
    floor_step: float = 0.5
    contact_inset: float = 0.0


@dataclass
class EnvConfig:
    name: str = "sim"
    backend: Any = field(default_factory=lambda: {"_target_": "bbrl.backend.SimBackend"})
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    k_max: int = 160


@dataclass
class FeaturesConfig:
    size: int = 64
    sigma: float = 2.0
    cost: float = 1.0
    target_radius_px: int = 1
    target_channel: str = "field"


@dataclass
class TasksConfig:
    kind: str = "benchmark"  # "benchmark" (optionally a subset by name) or "files"
    names: list[str] | None = None
    files: list[str] = field(default_factory=list)


@dataclass
class AgentConfig:
    widths: list[int] = field(default_factory=lambda: [16, 32, 64])
    residual: bool = True
    gamma: float = 0.9
    lr: float = 5e-4
    batch_size: int = 32
    episodes: int = 50
    n_policy_iter: int = 2
    n_optim_iter: int = 10
    working_set: int = 256  # per policy iteration, batches come from this many uniformly drawn transitions
    target_eval: str = "online"  # which network evaluates Ψ(S', A'): "online" (Algorithm 1) or "target"
    q_loss_weight: float = 0.01
    n_step: int = 1
    dead_end_cost: bool = False  # charge a dead end the unused block budget (bbrl/replay.py)
    epsilon_start: float = 0.0
    epsilon_end: float = 0.0
    epsilon_decay_episodes: int = 25
    bf16: bool = True
    grad_clip: float = 10.0
    candidate_chunk: int = 256


@dataclass
class BufferConfig:
    capacity: int = 10000


@dataclass
class LoggerConfig:
    backend: str = "csv"  # "csv" or "tensorboard"
    record: str = "final"  # Rerun recordings of evaluation episodes: "none", "final", "every", "every_n"
    record_every: int = 10
    progress: bool = True


@dataclass
class DebugConfig:
    profile: str = "none"


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    tasks: TasksConfig = field(default_factory=TasksConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    debug: DebugConfig = field(default_factory=DebugConfig)
    robot: Any = None
    seed: int = 0
    device: str = "cpu"
    resume: str | None = None
    stop_after_episode: int | None = None  # end the run after this episode (used to test resume)


@dataclass
class EvalConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    tasks: TasksConfig = field(default_factory=TasksConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    robot: Any = None
    policy: str = "beam"  # random | greedy | beam | checkpoint
    checkpoint: str | None = None
    record: bool = False
    seed: int = 0
    beam_width: int = 128
    device: str = "cpu"
    trials: int = 1
    max_steps: int | None = None


@dataclass
class DeployConfig(EvalConfig):
    plan_tolerance: float = 0.05  # a planner keeps its plan while every block is this close to it
    plan_angle_tolerance_deg: float = 0.01  # ... and turned by at most this much (degrees)
    frames: bool = True  # save the camera frames under RUN_DIR/frames


def register() -> None:
    """Register the schemas (``train_schema``, ``eval_schema``, ``deploy_schema``) with Hydra's ConfigStore."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="eval_schema", node=EvalConfig)
    cs.store(name="deploy_schema", node=DeployConfig)


def tasks_from(cfg: DictConfig | TasksConfig) -> list[Task]:
    """The task list a config selects (benchmark, a named subset of it, or task files)."""
    if cfg.kind == "benchmark":
        tasks = benchmark()
        if cfg.names:
            by_name = {t.name: t for t in tasks}
            by_number = {t.name.split("_")[0]: t for t in tasks}
            unknown = [n for n in cfg.names if n not in by_name and n not in by_number]
            if unknown:
                raise TaskError(f"tasks.names: unknown benchmark task(s) {unknown}; known: {sorted(by_name)}")
            tasks = [by_name.get(n) or by_number[n] for n in cfg.names]
        return tasks
    if cfg.kind == "files":
        if not cfg.files:
            raise TaskError("tasks=files needs tasks.files=[a.yaml,b.yaml]")
        return load_tasks([Path(f) for f in cfg.files])
    raise TaskError(f"tasks.kind: expected 'benchmark' or 'files', got {cfg.kind!r}")


def physics_from(cfg: DictConfig | PhysicsConfig) -> Physics:
    return Physics(
        actions=ActionSet(offsets=tuple(float(o) for o in cfg.offsets), floor_step=float(cfg.floor_step)),
        mu=float(cfg.mu),
        tol=float(cfg.tol),
        angle_tol_deg=float(cfg.angle_tol_deg),
        contact_inset=float(cfg.contact_inset),
    )


def features_from(cfg: DictConfig | FeaturesConfig) -> FeatureSpec:
    return FeatureSpec(size=int(cfg.size), sigma=float(cfg.sigma), cost=float(cfg.cost),
                       target_radius_px=int(cfg.target_radius_px), target_channel=str(cfg.target_channel))  # fmt: skip


def backend_from(cfg: DictConfig):
    """Instantiate ``cfg.env.backend`` (``_target_``); the robot backend lives in the ``robot`` package."""
    from hydra.utils import instantiate

    return instantiate(cfg.env.backend, _convert_="all")


def env_from(cfg: DictConfig, tasks: list[Task] | None = None):
    """The :class:`bbrl.env.AssemblyEnv` a config describes (its tasks unless ``tasks`` is given)."""
    from bbrl.env import AssemblyEnv

    return AssemblyEnv(
        tasks if tasks is not None else tasks_from(cfg.tasks),
        backend=backend_from(cfg),
        physics=physics_from(cfg.env.physics),
        feature_spec=features_from(cfg.features),
        k_max=int(cfg.env.k_max),
        seed=int(cfg.seed),
    )
