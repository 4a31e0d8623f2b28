"""Deep Q-learning with successor features — Algorithm 1 of the paper — as a readable loop.

``python -m bbrl.train env=sim tasks=all`` runs the paper protocol (M = 50 episodes over
the 15 tasks, γ = 0.9, lr = 5·10⁻⁴ at the start, here decaying linearly to ``agent.lr_end`` by the
last episode; ``agent.lr_end=5e-4`` is the paper's constant rate). ``debug=smoke`` is a 2-episode, 2-task, tiny-net run
for tests. ``resume=RUN_DIR`` continues a stopped or killed run from its last checkpoint
(it reuses that run's configuration and directory). Everything the run produces is listed
in :mod:`bbrl.tracking`.

Every setting comes from the config (``conf/agent/sf_dqn.yaml`` holds the values and why;
the README's learning section tabulates them): per episode one rollout on every task with
ε-greedy exploration decaying from ``epsilon_start`` to ``epsilon_end``; with
``agent.hindsight`` every failed rollout is stored a second time, relabelled as the solution
of the targets it reached (:mod:`bbrl.hindsight`); with ``agent.restarts`` = k, every task the
last greedy pass failed also gets k rollouts that replay a prefix of one of its best trajectories
so far and explore from there (:mod:`bbrl.archive`; only the explored steps are stored as
on-policy data); with ``agent.demo_episodes`` = N (a labelled variant, off by default), each of the
first N episodes also stores every task's stored solution as off-policy data
(:mod:`bbrl.demonstration`; records kind ``demo``); with ``agent.guided_width`` = W > 0, every task
the last greedy pass failed also gets a beam search of width W scored by the learned Q
(:mod:`bbrl.guided_search`), whose plan is stored as off-policy data (records kind ``guided``); with
``agent.solution_replays`` = k, every task the last greedy pass failed for which a rollout of this run
has built a solution that stands in the engine gets its best such solution rebuilt and stored k more
times as off-policy data (self-imitation; records kind ``replay``), and is no longer searched; then
``n_policy_iter`` target-network
updates with ``n_optim_iter`` Adam steps on batches of ``B`` each (drawn from a working set
of ``working_set`` transitions per update, uniformly or, with ``buffer=prioritized``, by their
last error in Q units: :class:`bbrl.replay.TransitionReplay`), n-step targets cut at the
first exploratory action (:func:`bbrl.replay.windows`), ``Ψ(S', A')`` evaluated by the online
network as Algorithm 1 prints (``agent.target_eval=target`` for the DQN variant), and with
``agent.return_bound`` each target raised to the episode's own achieved successor features
where those are worth more (:class:`bbrl.loss.SuccessorFeatureLoss`). With ε > 0
a greedy pass after the update gives the solved-task curve (its transitions are stored as well with
``agent.store_greedy``, not in the paper); each solution it counts is also
placed, block by block, in the rigid-body engine (``train/solved_standing``: the count that
stands at every step). The run ends with a greedy evaluation and ``policy.pt`` (the network
and its features, no buffer: what ``bbrl.evaluate policy=checkpoint`` and ``bbrl.deploy``
load).
"""

from __future__ import annotations

import logging
import math
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.objectives import HardUpdate

from bbrl import config, features
from bbrl.archive import EpisodeArchive, PrefixPolicy, Trajectory, placement_key, trajectory_of
from bbrl.demonstration import PlanPolicy, Plans, demonstration_plans
from bbrl.env import AssemblyEnv
from bbrl.guided_search import guided_beam
from bbrl.hindsight import relabel
from bbrl.loss import SuccessorFeatureLoss
from bbrl.nets import SuccessorFeatures, resolve_bf16
from bbrl.policy import SuccessorFeaturePolicy, save_policy
from bbrl.progress import progress_bar
from bbrl.protocol import first_successes
from bbrl.replay import TransitionReplay
from bbrl.rollout import EpisodeResult, commanded_block, recording_path, run_episode, summarize
from bbrl.search import PlanError
from bbrl.tracking import RunTracker, atomic_torch_save
from bbrl.world import EngineSettings

log = logging.getLogger(__name__)
config.register()


def epsilon_at(episode: int, start: float, end: float, decay_episodes: int) -> float:
    """Linear ε decay from ``start`` (episode 0) to ``end`` (episode ``decay_episodes`` and after)."""
    if decay_episodes <= 0:
        return end
    frac = min(1.0, episode / decay_episodes)
    return start + frac * (end - start)


def lr_at(episode: int, lr: float, lr_end: float, episodes: int) -> float:
    """The learning rate of ``episode`` (1-based): linear from ``lr`` (episode 1) to ``lr_end`` (the last one)."""
    if lr <= 0 or lr_end <= 0:
        raise ValueError(f"agent.lr and agent.lr_end must be positive, got {lr} and {lr_end}")
    if episodes <= 1:
        return lr
    frac = min(1.0, max(0.0, (episode - 1) / (episodes - 1)))
    return lr + frac * (lr_end - lr)


@dataclass
class Timers:
    """Seconds per named phase of one episode."""

    seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    t0: float = field(default_factory=time.perf_counter)  # when the episode started

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - t0


@dataclass
class Learner:
    """Ψθ, its loss with the target network θ̄, the optimiser, the replay buffer and the acting policy."""

    net: SuccessorFeatures
    net_config: dict[str, Any]
    loss: SuccessorFeatureLoss
    target_updater: HardUpdate
    optimizer: torch.optim.Optimizer
    replay: TransitionReplay
    policy: SuccessorFeaturePolicy
    archive: EpisodeArchive  # per task, its best trajectories (the restarts' prefixes; filled only with agent.restarts)
    #: per task, the best solution (by discounted return) a rollout of this run built that stands in the engine
    #: (agent.solution_replays; filled only then)
    solutions: EpisodeArchive
    #: per task, whether the last greedy pass solved it (a task it did not gets agent.restarts restarted rollouts)
    last_greedy_solved: list[bool] = field(default_factory=list)
    target_version: int = 0  # how many times θ̄ ← θ ran (the A' cache is valid for one version)
    grad_steps: int = 0
    hindsight_episodes: int = 0  # relabelled episodes stored (agent.hindsight)
    #: agent.demo_episodes: the stored solution of each task that has one (bbrl.demonstration); empty when off
    demo_plans: Plans = field(default_factory=dict)
    last_checkpoint_s: float = 0.0  # seconds the last checkpoint took to write
    #: the loss module's diagnostics of the last update, per Adam step (logged as loss/*)
    diagnostics: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))


def reach_support_level(radius: float, spec: features.FeatureSpec) -> float | None:
    """The target-field level ``exp(-R² / (2σ²))`` inside which the future reach is predicted (``None``: R = 0)."""
    if radius < 0:
        raise ValueError(f"agent.reach_support_radius must be >= 0 block units, got {radius}")
    if radius == 0:
        return None
    if spec.target_channel != "field":
        raise ValueError(
            "agent.reach_support_radius > 0 reads the distance to the targets off the target field: it needs "
            f"features.target_channel=field (got {spec.target_channel!r}); or set agent.reach_support_radius=0"
        )
    return math.exp(-(radius**2) / (2 * spec.sigma**2))


def make_learner(a: DictConfig, b: DictConfig, env: AssemblyEnv, seed: int, device: torch.device,
                 engine: EngineSettings | None = None) -> Learner:  # fmt: skip
    """Replay buffer D, Ψθ with random weights θ, target network θ̄ ← θ (Algorithm 1, lines 2-4).

    ``engine``: the engine a demonstration must stand in (``agent.demo_episodes`` > 0; ``None``: RBE alone).
    """
    net_config = {
        "widths": list(a.widths),
        "bf16": resolve_bf16(a.bf16),  # auto: bf16 where the CPU has it natively; stored resolved
        "residual": bool(a.residual),
        "reach_support": reach_support_level(float(a.reach_support_radius), env.feature_spec),
        "reach_at": env.feature_spec.reach_at,  # the residual's φ(S, A) is the features' own
    }
    net = SuccessorFeatures(**net_config).to(device)
    loss = SuccessorFeatureLoss(net, gamma=float(a.gamma), target_eval=str(a.target_eval),
                                q_weight=float(a.q_loss_weight), return_bound=bool(a.return_bound),
                                reach_count_weight=float(a.reach_count_weight),
                                reach_unit=env.feature_spec.pixels_per_unit_area)  # fmt: skip
    target_updater = HardUpdate(loss, value_network_update_interval=1)
    optimizer = torch.optim.Adam(loss.parameters(), lr=float(a.lr))
    replay = TransitionReplay(int(b.capacity), int(a.batch_size), env.feature_spec, seed=seed, n_step=int(a.n_step),
                              gamma=float(a.gamma), dead_end_cost=bool(a.dead_end_cost),
                              task_images=env.task_images, reward_fields=env.reward_fields,
                              returns=bool(a.return_bound), priority_alpha=float(b.priority_alpha),
                              priority_beta=float(b.priority_beta), priority_eps=float(b.priority_eps))  # fmt: skip
    policy = SuccessorFeaturePolicy(net, epsilon=float(a.epsilon_start), seed=seed, chunk=int(a.candidate_chunk))
    if int(a.restarts) < 0:
        raise ValueError(f"agent.restarts must be >= 0 extra rollouts per task, got {a.restarts}")
    archive = EpisodeArchive(len(env.tasks), int(a.restart_keep), seed=seed + 7919)
    if int(a.guided_width) < 0:
        raise ValueError(f"agent.guided_width must be >= 0 (0: no guided search), got {a.guided_width}")
    if int(a.guided_width) > 0 and not env.backend.exact:
        raise ValueError("agent.guided_width > 0 replays the search's plan through the env, which needs an exact "
                         "backend (no placement noise): set agent.guided_width=0")  # fmt: skip
    if int(a.demo_episodes) < 0:
        raise ValueError(f"agent.demo_episodes must be >= 0 episodes (0: no demonstrations), got {a.demo_episodes}")
    demo_plans: Plans = {}
    if int(a.demo_episodes) > 0:
        demo_plans, left_out = demonstration_plans(env.tasks, env.physics, engine)
        if left_out:
            log.warning("agent.demo_episodes: no stored solution that replays (and stands) for %s", ", ".join(left_out))
    if int(a.solution_replays) < 0:
        raise ValueError(f"agent.solution_replays must be >= 0 replays per episode (0: none), got {a.solution_replays}")
    if int(a.solution_replays) > 0 and not env.backend.exact:
        raise ValueError("agent.solution_replays > 0 rebuilds a found solution by replaying its actions, which needs "
                         "an exact backend (no placement noise): set agent.solution_replays=0")  # fmt: skip
    solutions = EpisodeArchive(len(env.tasks), 1, seed=seed + 104729)
    return Learner(net, net_config, loss, target_updater, optimizer, replay, policy, archive, solutions,
                   last_greedy_solved=[True] * len(env.tasks), demo_plans=demo_plans)  # fmt: skip


def train(cfg: DictConfig, run_dir: Path) -> dict[str, object]:
    """Algorithm 1. Returns the run summary (also written to ``summary.json``)."""
    cfg, run_dir, ckpt = _resume_or_start(cfg, run_dir)
    torch.manual_seed(int(cfg.seed))
    if cfg.torch_threads is not None:
        torch.set_num_threads(int(cfg.torch_threads))
    a = cfg.agent
    device = torch.device(cfg.device)
    env = config.env_from(cfg)
    if bool(a.return_bound) and not env.backend.exact:
        raise ValueError(
            "agent.return_bound=true assumes a deterministic world (an episode's return bounds Q* from below only "
            "when its trajectory can be built again), but the backend places with noise: set agent.return_bound=false"
        )
    engine = instantiate(cfg.engine)  # the independent judge of the solutions the curve counts
    learner = make_learner(a, cfg.buffer, env, int(cfg.seed), device, engine)
    tracker = RunTracker(run_dir, OmegaConf.to_yaml(cfg, resolve=True), int(cfg.seed), str(cfg.logger.backend),
                         resumed_from_episode=ckpt["episode"] if ckpt else None)  # fmt: skip
    start = _restore(ckpt, learner, env, tracker) if ckpt else 0
    t_run = time.perf_counter() - (ckpt["elapsed_s"] if ckpt else 0.0)
    episodes = int(a.episodes)
    with progress_bar(episodes, "train", initial=start, enabled=bool(cfg.logger.progress)) as bar:
        for episode in range(start + 1, episodes + 1):
            timers = Timers()
            policy = learner.policy
            policy.epsilon = epsilon_at(episode - 1, float(a.epsilon_start), float(a.epsilon_end),
                                        int(a.epsilon_decay_episodes))  # fmt: skip
            inference0, n_evaluated0 = policy.inference_seconds, policy.n_candidates_evaluated
            for group in learner.optimizer.param_groups:
                group["lr"] = lr_at(episode, float(a.lr), float(a.lr_end), int(a.episodes))

            # Add transitions to the replay buffer by running the policy on all tasks (lines 6-12).
            # A torchrl Collector does not fit here: Algorithm 1 needs exactly one complete episode
            # per task from the empty assembly per iteration, with the latest weights, and the
            # policy's per-step decision data (Q values, Ψ) for recordings; a Collector yields
            # fixed-size frame batches that cut across episodes and tasks.
            with timers("rollout"):
                results = [_collect(env, learner, ti, cfg, run_dir, episode) for ti in range(len(env.tasks))]
                # agent.restarts: tasks the last greedy pass failed also explore from their best trajectories' states
                restarted, replayed = [], 0
                for ti, done in enumerate(learner.last_greedy_solved):
                    for _ in range(0 if done else int(a.restarts)):
                        if (out := _restart(env, learner, ti, cfg)) is not None:
                            restarted.append(out[0])
                            replayed += out[1]
                # agent.demo_episodes: the stored solutions as off-policy data (a labelled variant, off by default)
                demos = [_demonstrate(env, learner, ti, cfg) for ti in sorted(learner.demo_plans)
                         ] if episode <= int(a.demo_episodes) else []  # fmt: skip
                # agent.solution_replays: a failed task's best standing solution found so far, stored again
                failed = [ti for ti, done in enumerate(learner.last_greedy_solved) if not done]
                replays = [_replay_solution(env, learner, ti, cfg) for ti in failed if learner.solutions.best[ti]
                           for _ in range(int(a.solution_replays))]  # fmt: skip
                # agent.guided_width: tasks the last greedy pass failed also get a beam search guided by the learned Q
                # (with agent.solution_replays, only those no rollout has solved yet)
                guided = [_guided(env, learner, ti, cfg) for ti in failed
                          if not (int(a.solution_replays) > 0 and learner.solutions.best[ti])
                          ] if int(a.guided_width) > 0 else []  # fmt: skip
            timers.seconds["inference"] = policy.inference_seconds - inference0
            rollout_steps = sum(len(r.steps) for r in results + restarted + demos + guided + replays)
            explored = results if policy.epsilon > 0 else []

            # Update the policy using the transitions stored in the replay buffer (lines 13-20).
            images = (learner.replay.task_images.to(device), learner.replay.reward_fields.to(device))
            losses, n_recomputed = update(learner, a, images, device, timers)

            # With ε > 0 the rollouts explore; the solved-task curve comes from a greedy pass, whose
            # transitions are stored too with agent.store_greedy (used from the next episode's update on).
            if policy.epsilon > 0:
                eps, policy.epsilon = policy.epsilon, 0.0
                with timers("greedy"):
                    results = []
                    for ti in range(len(env.tasks)):
                        r = run_episode(env, policy, ti, gamma=float(a.gamma), keep_transitions=bool(a.store_greedy))
                        results.append(_store(env, learner, ti, cfg, r) if bool(a.store_greedy) else r)
                policy.epsilon = eps
            if int(a.restarts) > 0 and explored:  # a separate greedy pass: its episodes are restart points too
                for r in results:
                    _archive(learner.archive, r)
            learner.last_greedy_solved = [r.solved for r in results]

            with timers("engine_check"):  # does each solution stand in the engine, placed exactly?
                standing = [r.stands(engine) for r in results]
                standing_explored = [r.stands(engine) for r in explored]
                standing_restarted = [r.stands(engine) for r in restarted]
                standing_guided = [r.stands(engine) for r in guided]
            if int(a.solution_replays) > 0:  # the best standing solution of each task so far, from any rollout
                every = results + explored + restarted + guided
                found = standing + standing_explored + standing_restarted + standing_guided
                for r in (r for r, st in zip(every, found, strict=True) if st):
                    _archive(learner.solutions, r)
            s = summarize(results)
            s["solved_standing"] = sum(standing)
            timers.seconds["episode"] = time.perf_counter() - timers.t0
            row = _metrics_row(episode, s, len(env.tasks), learner, losses, timers, rollout_steps, n_recomputed,
                               policy.n_candidates_evaluated - n_evaluated0, time.perf_counter() - t_run)  # fmt: skip
            records = (_records(episode, results, standing, "greedy")
                       + _records(episode, explored, standing_explored, "explore")
                       + _records(episode, restarted, standing_restarted, "restart")
                       + _records(episode, demos, [r.solved for r in demos], "demo")
                       + _records(episode, guided, standing_guided, "guided")
                       + _records(episode, replays, [r.solved for r in replays], "replay"))  # fmt: skip
            row["train/restarts"] = len(restarted)
            row["train/restarts_solved"] = sum(r.solved for r in restarted)
            row["train/restart_replayed"] = replayed  # steps replayed from the archive (not stored on-policy)
            row["train/demos"] = len(demos)
            row["train/guided"] = len(guided)
            row["train/guided_solved"] = sum(r.solved for r in guided)
            row["train/solution_replays"] = len(replays)
            tracker.log_episode(row, records)
            _log_episode(row, episodes)
            bar.update()
            bar.set_postfix_str(f"solved {s['solved']}/{len(env.tasks)}")
            t_ckpt = time.perf_counter()
            _save_checkpoint(run_dir, episode, cfg, learner, env, tracker, time.perf_counter() - t_run)
            learner.last_checkpoint_s = time.perf_counter() - t_ckpt
            if cfg.stop_after_episode is not None and episode >= int(cfg.stop_after_episode):
                log.info("stopping after episode %d (stop_after_episode)", episode)
                return {"stopped_after": episode, "run_dir": str(run_dir)}

    summary = _finish(cfg, run_dir, env, learner.policy, tracker, time.perf_counter() - t_run, learner.net_config)
    env.close()
    return summary


def _collect(env: AssemblyEnv, learner: Learner, task_index: int, cfg: DictConfig, run_dir: Path,
             episode: int) -> EpisodeResult:  # fmt: skip
    """One episode on one task with the acting policy; its transitions go to the replay buffer."""
    task = env.tasks[task_index]
    recorded = _records_episode(cfg, episode, last=episode == int(cfg.agent.episodes))
    path = recording_path(run_dir / "recordings", task.name, 0, episode) if recorded else None
    r = run_episode(env, learner.policy, task_index, gamma=float(cfg.agent.gamma), record_to=path,
                    recording_id=f"{task.name}-ep{episode}", keep_transitions=True)  # fmt: skip
    if int(cfg.agent.restarts) > 0:
        _archive(learner.archive, r)
    return _store(env, learner, task_index, cfg, r)


def _demonstrate(env: AssemblyEnv, learner: Learner, task_index: int, cfg: DictConfig) -> EpisodeResult:
    """The task's stored solution run through the env, stored as off-policy data (``agent.demo_episodes``)."""
    task = env.tasks[task_index]
    r = run_episode(env, PlanPolicy(learner.demo_plans), task_index, gamma=float(cfg.agent.gamma),
                    keep_transitions=True)  # fmt: skip
    if not r.solved:
        raise PlanError(f"{task.name}: its stored solution, replayed in the env, ended {r.outcome} after "
                        f"{r.n_blocks} blocks")  # fmt: skip
    return _store(env, learner, task_index, cfg, r, on_policy=False)  # solved: no hindsight copy


def _guided(env: AssemblyEnv, learner: Learner, task_index: int, cfg: DictConfig) -> EpisodeResult:
    """A beam search guided by the learned Q (:mod:`bbrl.guided_search`), replayed through the env and stored.

    Stored as off-policy data (the search chose the actions, not the greedy policy: one-step windows), and with
    ``agent.hindsight`` a failed plan is relabelled too.
    """
    a = cfg.agent
    plan = guided_beam(learner.net, env.tasks[task_index], env.physics, env.feature_spec, int(a.guided_width),
                       float(a.gamma), int(a.candidate_chunk))  # fmt: skip
    r = run_episode(env, PlanPolicy({task_index: plan.blocks}), task_index, gamma=float(a.gamma),
                    keep_transitions=True)  # fmt: skip
    if r.solved != plan.solved:
        raise PlanError(f"{env.tasks[task_index].name}: the guided search's plan, replayed in the env, ended "
                        f"{r.outcome} after {r.n_blocks} blocks (the search: solved={plan.solved})")  # fmt: skip
    return _store(env, learner, task_index, cfg, r, on_policy=False)


def _archive(archive: EpisodeArchive, r: EpisodeResult) -> None:
    """Offer an episode to ``archive`` (its actions, the blocks they placed, its discounted return)."""
    placements = [placement_key(**s.commanded) for s in r.steps]  # type: ignore[arg-type]
    archive.add(r.task_index, trajectory_of([s.action for s in r.steps], placements, r.discounted_return, r.solved))


def _replay_solution(env: AssemblyEnv, learner: Learner, task_index: int, cfg: DictConfig) -> EpisodeResult:
    """The task's best standing solution found by this run, rebuilt action by action and stored again.

    ``agent.solution_replays`` (self-imitation): the solution came from one of the learner's own
    rollouts (exploring, restarted, guided or greedy), never from a planner or a stored file. The
    simulated world is deterministic, so its actions rebuild it exactly (each replayed action must place
    the block it placed then: :class:`bbrl.archive.PrefixPolicy`); stored as off-policy data (one-step
    windows), since the greedy policy did not choose those actions this episode.
    """
    best = learner.solutions.best[task_index][0]
    task = env.tasks[task_index]

    def refuse(td: TensorDictBase) -> TensorDictBase:
        raise PlanError(f"{task.name}: the archived solution's block {policy.replayed} is not the candidate it "
                        "placed when it was found (the world did not repeat itself)")  # fmt: skip

    policy = PrefixPolicy(refuse, best, lambda td, a: placement_key(**commanded_block(td, a).as_dict()))
    r = run_episode(env, policy, task_index, gamma=float(cfg.agent.gamma), keep_transitions=True)
    if not r.solved or policy.replayed != len(best.actions):
        raise PlanError(f"{task.name}: the archived solution, replayed in the env, ended {r.outcome} after "
                        f"{r.n_blocks} of its {len(best.actions)} blocks")  # fmt: skip
    return _store(env, learner, task_index, cfg, r, on_policy=False)  # solved: no hindsight copy


def _restart(env: AssemblyEnv, learner: Learner, task_index: int,
             cfg: DictConfig) -> tuple[EpisodeResult, int] | None:  # fmt: skip
    """One rollout that replays a prefix of an archived trajectory, then explores (``agent.restarts``).

    Stores only the explored steps as on-policy data (the prefix is in the buffer already); with
    ``agent.hindsight`` the whole episode is relabelled. Returns the episode and how many steps were
    replayed; ``None`` when the task has no prefix yet.
    """
    prefix: Trajectory | None = learner.archive.prefix(task_index)
    if prefix is None:
        return None
    policy = PrefixPolicy(learner.policy, prefix, lambda td, a: placement_key(**commanded_block(td, a).as_dict()))
    r = run_episode(env, policy, task_index, gamma=float(cfg.agent.gamma), keep_transitions=True)
    _archive(learner.archive, r)
    return _store(env, learner, task_index, cfg, r, skip=policy.replayed), policy.replayed


def _store(env: AssemblyEnv, learner: Learner, task_index: int, cfg: DictConfig, r: EpisodeResult,
           skip: int = 0, on_policy: bool = True) -> EpisodeResult:  # fmt: skip
    """Store an episode's transitions in the replay buffer (and, with ``agent.hindsight``, its relabelled copy).

    ``skip``: the first steps are not stored as on-policy data (a restart's replayed prefix); the
    relabelled copy is the whole episode. ``on_policy=False``: actions the greedy policy did not choose
    (a guided search's plan, a demonstration): one-step windows.
    """
    task = env.tasks[task_index]
    learner.replay.add_episode(r.transitions[skip:], learner.target_version, max_blocks=task.max_blocks,
                               on_policy=on_policy)  # fmt: skip
    if bool(cfg.agent.hindsight):
        # the failed episode, retold as the solution of the task it did solve (bbrl.hindsight)
        slot = learner.replay.n_tasks
        relabelled = relabel(task, r.transitions, env.feature_spec, slot)
        if relabelled is not None:
            new_task, steps = relabelled
            learner.replay.add_task(torch.from_numpy(features.task_image(new_task, env.feature_spec)),
                                    torch.from_numpy(features.reward_field(new_task, env.feature_spec)))  # fmt: skip
            learner.replay.add_episode(steps, learner.target_version, max_blocks=task.max_blocks, on_policy=False)
            learner.hindsight_episodes += 1
    r.transitions.clear()
    return r


def update(learner: Learner, a: DictConfig, images: tuple[torch.Tensor, torch.Tensor], device: torch.device,
            timers: Timers) -> tuple[list[float], int]:  # fmt: skip
    """``n_policy_iter`` × (``n_optim_iter`` Adam steps, then θ̄ ← θ). Returns the losses and the A' recomputed."""
    replay, batch_size, chunk = learner.replay, int(a.batch_size), int(a.candidate_chunk)
    losses: list[float] = []
    diagnostics = learner.diagnostics
    diagnostics.clear()
    n_recomputed = 0

    def refresh(batch) -> None:  # A' by the current target network, for samples whose cache is stale
        nonlocal n_recomputed
        with timers("target_select"):
            n_recomputed += replay.refresh(batch, learner.loss, learner.target_version, *images, chunk)

    for _ in range(int(a.n_policy_iter)):
        pool = None
        if int(a.working_set) > 0:
            # A' depends only on the target network, fixed for this policy iteration: draw the
            # iteration's samples from one working set (uniform or prioritised draws) and compute its A' once.
            pool = replay.sample(int(a.working_set))
            refresh(pool)
        pool_next = None
        if pool is not None and a.target_eval == "target":
            # Ψ(S', A') by the target network is fixed until θ̄ ← θ: once per working set, not per step
            with timers("update"):
                pool_next = torch.cat(
                    [
                        learner.loss.next_successor(replay.loss_batch(pool[i : i + chunk], *images).to(device))
                        for i in range(0, len(pool), chunk)
                    ]
                )
        for _ in range(int(a.n_optim_iter)):
            if pool is None:
                batch = replay.sample()
                refresh(batch)
            else:
                rows = torch.randint(len(pool), (batch_size,), generator=replay.generator)
                batch = pool[rows]
            with timers("update"):
                td = replay.loss_batch(batch, *images).to(device)
                if pool_next is not None:
                    td["next_successor"] = pool_next[rows.to(pool_next.device)]
                out = learner.loss(td)
                if replay.prioritized:
                    replay.update_priority(batch["index"], out["q_error"].cpu())
                learner.optimizer.zero_grad(set_to_none=True)
                (out["loss_sf"] + out.get("loss_q", 0.0) + out.get("loss_reach", 0.0)).backward()
                if a.grad_clip and a.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(learner.loss.parameters(), float(a.grad_clip))
                learner.optimizer.step()
            learner.grad_steps += 1
            losses.append(float(out["loss_sf"].detach()))
            diagnostics["td_error"].append(float(out["td_error"]))
            diagnostics["psi_mass"].append(float(out["psi_mass"]))
            diagnostics["reach_mass"].append(float(out["reach_mass"]))
            if "raised" in out.keys():
                diagnostics["raised"].append(float(out["raised"]))
            for extra in ("loss_q", "loss_reach"):
                if extra in out.keys():
                    diagnostics[extra].append(float(out[extra].detach()))
        learner.target_updater.step()  # θ̄ ← θ
        learner.target_version += 1
    return losses, n_recomputed


def _records_episode(cfg: DictConfig, episode: int, last: bool) -> bool:
    """Whether the rollouts of ``episode`` are recorded (``logger.record``; the final evaluation is separate)."""
    mode = cfg.logger.record
    return mode == "every" or (mode == "every_n" and (episode % int(cfg.logger.record_every) == 0 or last))


def _resume_or_start(cfg: DictConfig, run_dir: Path) -> tuple[DictConfig, Path, dict[str, Any] | None]:
    """With ``resume=RUN_DIR``: that run's config and directory and its last checkpoint; else ``cfg`` as given."""
    if not cfg.resume:
        return cfg, run_dir, None
    run_dir = Path(cfg.resume)
    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
    stop_after = cfg.stop_after_episode
    missing = sorted(f"{group}.{k}" for group in ("agent", "buffer") for k in cfg[group]
                     if k not in ckpt["config"].get(group, {}))  # fmt: skip
    if missing:
        raise ValueError(
            f"{run_dir}: its checkpoint predates the settings {', '.join(missing)}; resume it with the code "
            "that started it (its commit is in meta.json)"
        )
    cfg = OmegaConf.create(ckpt["config"])
    cfg.stop_after_episode = stop_after
    cfg.resume = str(run_dir)
    return cfg, run_dir, ckpt


def _save_checkpoint(run_dir: Path, episode: int, cfg: DictConfig, learner: Learner, env: AssemblyEnv,
                     tracker: RunTracker, elapsed_s: float) -> None:  # fmt: skip
    """Everything :func:`_restore` needs to continue after ``episode`` as if the run had not stopped."""
    atomic_torch_save(
        {
            "episode": episode,
            "config": OmegaConf.to_container(cfg, resolve=True),
            "net_config": learner.net_config,
            "net": learner.net.state_dict(),
            "loss": learner.loss.state_dict(),
            "optimizer": learner.optimizer.state_dict(),
            "replay": learner.replay.state_dict(),
            "rng": {"torch": torch.get_rng_state(), "policy": learner.policy.rng.bit_generator.state},
            "env": env.state_dict(),
            "target_version": learner.target_version,
            "grad_steps": learner.grad_steps,
            "hindsight_episodes": learner.hindsight_episodes,
            "archive": learner.archive.state_dict(),
            "solutions": learner.solutions.state_dict(),
            "last_greedy_solved": list(learner.last_greedy_solved),
            "metrics": tracker.metrics,
            "records": tracker.records,
            "elapsed_s": elapsed_s,
        },
        run_dir / "checkpoints" / "last.pt",
    )


def restore_learner(ckpt: dict[str, Any], learner: Learner) -> None:
    """Load the learner's part of a checkpoint (networks, optimiser, replay, counters) into a fresh learner."""
    learner.loss.load_state_dict(ckpt["loss"])
    learner.optimizer.load_state_dict(ckpt["optimizer"])
    learner.replay.load_state_dict(ckpt["replay"])
    learner.policy.rng.bit_generator.state = ckpt["rng"]["policy"]
    learner.target_version, learner.grad_steps = ckpt["target_version"], ckpt["grad_steps"]
    learner.hindsight_episodes = int(ckpt.get("hindsight_episodes", 0))
    if "archive" in ckpt:  # checkpoints before agent.restarts have none (and ran without restarts)
        learner.archive.load_state_dict(ckpt["archive"])
        learner.last_greedy_solved = [bool(v) for v in ckpt["last_greedy_solved"]]
    if "solutions" in ckpt:  # checkpoints before agent.solution_replays have none (and ran without it)
        learner.solutions.load_state_dict(ckpt["solutions"])


def _restore(ckpt: dict[str, Any], learner: Learner, env: AssemblyEnv, tracker: RunTracker) -> int:
    """Load a checkpoint of :func:`_save_checkpoint` into a freshly built run; returns its episode."""
    restore_learner(ckpt, learner)
    torch.set_rng_state(ckpt["rng"]["torch"])
    env.load_state_dict(ckpt["env"])
    tracker.restore(ckpt["metrics"], ckpt["records"])
    log.info("resumed %s after episode %d", tracker.run_dir, ckpt["episode"])
    return int(ckpt["episode"])


def _metrics_row(episode: int, s: dict[str, Any], n_tasks: int, learner: Learner, losses: list[float],
                 timers: Timers, rollout_steps: int, n_recomputed: int, n_evaluated: int,
                 elapsed_s: float) -> dict[str, float]:  # fmt: skip
    """One row of ``metrics.csv``: learning curve (``train/``, ``loss/``), time split (``perf/``), counters.

    ``s`` summarises the episode's greedy results (the curve); ``rollout_steps`` counts the env steps of its
    rollouts (the step rate).
    """
    t = timers.seconds
    return {
        "episode": episode,
        "train/solved_tasks": s["solved"],
        "train/n_tasks": n_tasks,
        "train/solved_standing": s["solved_standing"],
        "train/mean_return": s["mean_return"],
        "train/mean_blocks": s["mean_blocks"],
        "train/epsilon": learner.policy.epsilon,
        "optim/lr": learner.optimizer.param_groups[0]["lr"],
        "loss/sf": float(np.mean(losses)) if losses else math.nan,
        **{f"loss/{k}": float(np.mean(v)) for k, v in sorted(learner.diagnostics.items()) if v},
        "perf/episode_s": round(t["episode"], 3),
        "perf/rollout_s": round(t["rollout"], 3),
        "perf/inference_s": round(t["inference"], 3),
        "perf/env_s": round(t["rollout"] - t["inference"], 3),
        "perf/update_s": round(t["update"], 3),
        "perf/target_select_s": round(t["target_select"], 3),
        "perf/greedy_s": round(t["greedy"], 3),
        "perf/engine_check_s": round(t["engine_check"], 3),
        "perf/last_checkpoint_s": round(learner.last_checkpoint_s, 3),
        "perf/env_steps_per_s": round(rollout_steps / t["rollout"], 3) if t["rollout"] > 0 else 0.0,
        "perf/candidates_evaluated": n_evaluated,
        "perf/targets_recomputed": n_recomputed,
        "perf/elapsed_s": round(elapsed_s, 3),
        "buffer/size": len(learner.replay),
        "buffer/hindsight_episodes": learner.hindsight_episodes,
        "optim/grad_steps": learner.grad_steps,
    }


def _records(episode: int, results: list[EpisodeResult], standing: list[bool], kind: str) -> list[dict[str, object]]:
    """One ``records.csv`` row per task and rollout kind ("greedy": the curve; "explore": the stored rollouts)."""
    return [{"episode": episode, "kind": kind, "task": r.task, "solved": r.solved, "stands": st,
             "n_blocks": r.n_blocks, "return": round(r.ret, 6), "outcome": r.outcome}
            for r, st in zip(results, standing, strict=True)]  # fmt: skip


def _log_episode(row: dict[str, float], episodes: int) -> None:
    log.info(
        "episode %3d/%d  solved %2d/%d (standing %2d)  return %7.3f  blocks %4.1f  loss %.4g  eps %.2f  "
        "%.1fs (rollout %.1f, update %.1f, targets %.1f)",
        row["episode"], episodes, row["train/solved_tasks"], row["train/n_tasks"], row["train/solved_standing"],
        row["train/mean_return"],
        row["train/mean_blocks"], row["loss/sf"], row["train/epsilon"], row["perf/episode_s"], row["perf/rollout_s"],
        row["perf/update_s"], row["perf/target_select_s"],
    )  # fmt: skip


def _finish(cfg: DictConfig, run_dir: Path, env: AssemblyEnv, policy: SuccessorFeaturePolicy, tracker: RunTracker,
            wall_clock_s: float, net_config: dict[str, Any]) -> dict[str, object]:  # fmt: skip
    """Final greedy evaluation (recorded if asked); ``eval.json``, ``policy.pt``, ``summary.json``, the figure."""
    import json

    policy.epsilon = 0.0
    policy.return_successor = True
    record = cfg.logger.record != "none"
    results = []
    for ti, task in enumerate(env.tasks):
        path = recording_path(run_dir / "recordings", task.name, 0) if record else None
        results.append(run_episode(env, policy, ti, gamma=float(cfg.agent.gamma), record_to=path,
                                   recording_id=f"{task.name}-final"))  # fmt: skip
    final = summarize(results)
    (run_dir / "eval.json").write_text(
        json.dumps({"tasks": [r.as_dict() for r in results], "summary": {**final, "policy": "checkpoint"}}, indent=1)
        + "\n", encoding="utf-8",
    )  # fmt: skip
    solved = [int(m["train/solved_tasks"]) for m in tracker.metrics]
    standing = [int(m.get("train/solved_standing", 0)) for m in tracker.metrics]
    best, best_standing = max(solved), max(standing)
    # in episode order; any rollout, greedy or exploring
    first, first_standing = first_successes(tracker.records, [t.name for t in env.tasks])
    summary = {
        "episodes": len(solved),
        "n_tasks": len(env.tasks),
        "solved_at": {str(e): solved[e - 1] for e in (10, 50) if e <= len(solved)},
        "solved_last": solved[-1],
        "best": best,
        "best_episode": solved.index(best) + 1,
        "solved_standing_at": {str(e): standing[e - 1] for e in (10, 50) if e <= len(standing)},
        "best_standing": best_standing,
        "best_standing_episode": standing.index(best_standing) + 1,
        "first_success": first,
        "first_standing_success": first_standing,
        "final_eval_solved": final["solved"],
        "final_eval_outcomes": final["outcomes"],
        "wall_clock_s": round(wall_clock_s, 1),
        "seed": int(cfg.seed),
    }
    save_policy(run_dir / "policy.pt", policy.net, net_config, dict(OmegaConf.to_container(cfg.features)),
                {"seed": int(cfg.seed), "episodes": len(solved), "gamma": float(cfg.agent.gamma),
                 "solved_last": solved[-1], "solved_standing_last": standing[-1]})  # fmt: skip
    tracker.finish(summary)
    log.info("final greedy evaluation: solved %d/%d; best during training %d at episode %d",
             final["solved"], len(env.tasks), best, summary["best_episode"])  # fmt: skip
    return summary


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    train(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
