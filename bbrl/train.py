"""Deep Q-learning with successor features — Algorithm 1 of the paper — as a readable loop.

``python -m bbrl.train env=sim tasks=all`` runs the paper protocol (M = 50 episodes over
the 15 tasks, γ = 0.9, lr = 5·10⁻⁴). ``debug=smoke`` is a 2-episode, 2-task, tiny-net run
for tests. ``resume=RUN_DIR`` continues a stopped or killed run from its last checkpoint
(it reuses that run's configuration and directory). Everything the run produces is listed
in :mod:`bbrl.tracking`.

Choices the paper leaves open (``conf/agent/sf_dqn.yaml``): batch ``B = 32``;
``n_policy_iter = 2`` target updates per episode with ``n_optim_iter = 10`` Adam steps
each (20 gradient steps per episode: enough to fit the new transitions, and cheap, because
every stale sample's target argmax costs a U-Net pass per candidate of its next state);
U-Net widths 16-32-64 under bf16 autocast on CPU; greedy rollouts (ε = 0) as in Algorithm 1;
``Ψ(S', A')`` evaluated by the online network as printed (``agent.target_eval=target`` for
the DQN variant).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from torchrl.objectives import HardUpdate

from bbrl import config, features
from bbrl.env import AssemblyEnv
from bbrl.loss import SuccessorFeatureLoss
from bbrl.nets import SuccessorFeatures
from bbrl.policy import SuccessorFeaturePolicy
from bbrl.replay import TransitionReplay
from bbrl.rollout import EpisodeResult, recording_path, run_episode, summarize
from bbrl.tracking import RunTracker, atomic_torch_save

log = logging.getLogger(__name__)
config.register()


def epsilon_at(episode: int, start: float, end: float, decay_episodes: int) -> float:
    """Linear ε decay from ``start`` (episode 0) to ``end`` (episode ``decay_episodes`` and after)."""
    if decay_episodes <= 0:
        return end
    frac = min(1.0, episode / decay_episodes)
    return start + frac * (end - start)


def _rng_state(env: AssemblyEnv, policy: SuccessorFeaturePolicy) -> dict:
    backend_rng = getattr(env.backend, "_rng", None)
    return {
        "torch": torch.get_rng_state(),
        "env": env._rng.bit_generator.state,
        "env_next_task": env._next_task,
        "backend": backend_rng.bit_generator.state if backend_rng is not None else None,
        "policy": policy.rng.bit_generator.state,
    }


def _set_rng_state(state: dict, env: AssemblyEnv, policy: SuccessorFeaturePolicy) -> None:
    torch.set_rng_state(state["torch"])
    env._rng.bit_generator.state = state["env"]
    env._next_task = state["env_next_task"]
    if state["backend"] is not None and getattr(env.backend, "_rng", None) is not None:
        env.backend._rng.bit_generator.state = state["backend"]
    policy.rng.bit_generator.state = state["policy"]


def _record_dir(cfg: DictConfig, episode: int, last: bool) -> bool:
    mode = cfg.logger.record
    return mode == "every" or (mode == "every_n" and (episode % int(cfg.logger.record_every) == 0 or last))


def train(cfg: DictConfig, run_dir: Path) -> dict[str, object]:
    """Algorithm 1. Returns the run summary (also written to ``summary.json``)."""
    if cfg.resume:
        run_dir = Path(cfg.resume)
        ckpt = torch.load(run_dir / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
        stop_after = cfg.stop_after_episode
        cfg = OmegaConf.create(ckpt["config"])
        cfg.stop_after_episode = stop_after
        cfg.resume = str(run_dir)
    else:
        ckpt = None
    torch.manual_seed(int(cfg.seed))
    torch.set_num_threads(max(1, torch.get_num_threads()))
    a = cfg.agent
    device = torch.device(cfg.device)

    # Initialize replay buffer D, Ψθ with random weights θ, target network θ̄ ← θ (Algorithm 1, lines 2-4).
    env = config.env_from(cfg)
    tasks = env.tasks
    spec = env.feature_spec
    net_config = {"widths": list(a.widths), "bf16": bool(a.bf16), "residual": bool(a.residual)}
    net = SuccessorFeatures(**net_config).to(device)
    loss_module = SuccessorFeatureLoss(net, gamma=float(a.gamma), target_eval=str(a.target_eval),
                                       q_weight=float(a.q_loss_weight))  # fmt: skip
    target_updater = HardUpdate(loss_module, value_network_update_interval=1)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=float(a.lr))
    replay = TransitionReplay(int(cfg.buffer.capacity), int(a.batch_size), spec, seed=int(cfg.seed),
                              n_step=int(a.n_step), gamma=float(a.gamma),
                              dead_end_cost=bool(a.dead_end_cost))  # fmt: skip
    policy = SuccessorFeaturePolicy(
        net, epsilon=float(a.epsilon_start), seed=int(cfg.seed), chunk=int(a.candidate_chunk)
    )
    task_images = torch.stack([torch.from_numpy(features.task_image(t, spec)) for t in tasks]).to(device)
    reward_fields = torch.stack([torch.from_numpy(features.reward_field(t, spec)) for t in tasks]).to(device)

    config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
    tracker = RunTracker(run_dir, config_yaml, int(cfg.seed), str(cfg.logger.backend),
                         resumed_from_episode=ckpt["episode"] if ckpt else None)  # fmt: skip
    start, target_version, grad_steps = 0, 0, 0
    if ckpt is not None:
        loss_module.load_state_dict(ckpt["loss"])
        optimizer.load_state_dict(ckpt["optimizer"])
        replay.load_state_dict(ckpt["replay"])
        _set_rng_state(ckpt["rng"], env, policy)
        start, target_version, grad_steps = ckpt["episode"], ckpt["target_version"], ckpt["grad_steps"]
        tracker.restore(ckpt["metrics"], ckpt["records"])
        log.info("resumed %s after episode %d", run_dir, start)

    t_run = time.perf_counter() - (ckpt["elapsed_s"] if ckpt else 0.0)
    for episode in range(start + 1, int(a.episodes) + 1):
        t_ep = time.perf_counter()
        policy.epsilon = epsilon_at(episode - 1, float(a.epsilon_start), float(a.epsilon_end),
                                    int(a.epsilon_decay_episodes))  # fmt: skip

        # Add transitions to the replay buffer by running the policy on all tasks (lines 6-12).
        # A torchrl Collector does not fit here: Algorithm 1 needs exactly one complete episode
        # per task from the empty assembly per iteration, with the latest weights, and the
        # policy's per-step decision data (Q values, Ψ) for recordings; a Collector yields
        # fixed-size frame batches that cut across episodes and tasks.
        record = _record_dir(cfg, episode, episode == int(a.episodes))
        inference0, n_eval0 = policy.inference_seconds, policy.n_candidates_evaluated
        results: list[EpisodeResult] = []
        for ti, task in enumerate(tasks):
            recorder = _recorder(run_dir, task, episode) if record else None
            try:
                r = run_episode(env, policy, ti, gamma=float(a.gamma), recorder=recorder, keep_transitions=True)
            finally:
                if recorder is not None:
                    recorder.close()
            replay.add_episode(r.transitions, target_version, max_blocks=task.max_blocks)
            r.transitions.clear()
            results.append(r)
        t_rollout = time.perf_counter() - t_ep
        t_inference = policy.inference_seconds - inference0
        n_steps = sum(len(r.steps) for r in results)

        # Update the policy using the transitions stored in the replay buffer (lines 13-20).
        losses, t_update, t_select, n_recomputed = [], 0.0, 0.0, 0
        working_set = int(a.working_set)
        for _ in range(int(a.n_policy_iter)):
            pool = None
            if working_set > 0:
                # A' depends only on the target network, fixed for this policy iteration: draw the
                # iteration's samples from one uniform working set and compute its A' once.
                pool = replay.sample(working_set)
                ts = time.perf_counter()
                n_recomputed += replay.refresh(pool, loss_module, target_version, task_images, reward_fields,
                                               int(a.candidate_chunk))  # fmt: skip
                t_select += time.perf_counter() - ts
            for _ in range(int(a.n_optim_iter)):
                if pool is None:
                    batch = replay.sample()
                    ts = time.perf_counter()
                    n_recomputed += replay.refresh(batch, loss_module, target_version, task_images, reward_fields,
                                                   int(a.candidate_chunk))  # fmt: skip
                    t_select += time.perf_counter() - ts
                else:
                    batch = pool[torch.randint(len(pool), (int(a.batch_size),), generator=replay.generator)]
                tu = time.perf_counter()
                out = loss_module(replay.loss_batch(batch, task_images, reward_fields).to(device))
                optimizer.zero_grad(set_to_none=True)
                (out["loss_sf"] + out.get("loss_q", 0.0)).backward()
                if a.grad_clip and a.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), float(a.grad_clip))
                optimizer.step()
                grad_steps += 1
                losses.append(float(out["loss_sf"].detach()))
                t_update += time.perf_counter() - tu
            target_updater.step()  # θ̄ ← θ
            target_version += 1

        # With ε > 0 the rollouts explore; the solved-task curve comes from a greedy pass (not stored).
        if policy.epsilon > 0:
            eps, policy.epsilon = policy.epsilon, 0.0
            results = [run_episode(env, policy, ti, gamma=float(a.gamma)) for ti in range(len(tasks))]
            policy.epsilon = eps

        # Tracking and checkpoint.
        s = summarize(results)
        t_episode = time.perf_counter() - t_ep
        row = {
            "episode": episode,
            "train/solved_tasks": s["solved"],
            "train/n_tasks": len(tasks),
            "train/mean_return": s["mean_return"],
            "train/mean_blocks": s["mean_blocks"],
            "train/epsilon": policy.epsilon,
            "loss/sf": float(np.mean(losses)) if losses else math.nan,
            "perf/episode_s": round(t_episode, 3),
            "perf/rollout_s": round(t_rollout, 3),
            "perf/inference_s": round(t_inference, 3),
            "perf/env_s": round(t_rollout - t_inference, 3),
            "perf/update_s": round(t_update, 3),
            "perf/target_select_s": round(t_select, 3),
            "perf/env_steps_per_s": round(n_steps / t_rollout, 3) if t_rollout > 0 else 0.0,
            "perf/candidates_evaluated": policy.n_candidates_evaluated - n_eval0,
            "perf/targets_recomputed": n_recomputed,
            "perf/elapsed_s": round(time.perf_counter() - t_run, 3),
            "buffer/size": len(replay),
            "optim/grad_steps": grad_steps,
        }
        records = [{"episode": episode, "task": r.task, "solved": r.solved, "n_blocks": r.n_blocks,
                    "return": round(r.ret, 6), "outcome": r.outcome} for r in results]  # fmt: skip
        tracker.log_episode(row, records)
        log.info(
            "episode %3d/%d  solved %2d/%d  return %7.3f  blocks %4.1f  loss %.4g  eps %.2f  "
            "%.1fs (rollout %.1f, update %.1f, targets %.1f)",
            episode, int(a.episodes), s["solved"], len(tasks), s["mean_return"], s["mean_blocks"], row["loss/sf"],
            policy.epsilon, t_episode, t_rollout, t_update, t_select,
        )  # fmt: skip
        atomic_torch_save(
            {
                "episode": episode,
                "config": OmegaConf.to_container(cfg, resolve=True),
                "net_config": net_config,
                "net": net.state_dict(),
                "loss": loss_module.state_dict(),
                "optimizer": optimizer.state_dict(),
                "replay": replay.state_dict(),
                "rng": _rng_state(env, policy),
                "target_version": target_version,
                "grad_steps": grad_steps,
                "metrics": tracker.metrics,
                "records": tracker.records,
                "elapsed_s": time.perf_counter() - t_run,
            },
            run_dir / "checkpoints" / "last.pt",
        )
        if cfg.stop_after_episode is not None and episode >= int(cfg.stop_after_episode):
            log.info("stopping after episode %d (stop_after_episode)", episode)
            return {"stopped_after": episode, "run_dir": str(run_dir)}

    summary = _finish(cfg, run_dir, env, policy, tracker, time.perf_counter() - t_run)
    env.close()
    return summary


def _recorder(run_dir: Path, task, episode: int | None):
    from bbrl.recording import EpisodeRecorder

    path = recording_path(run_dir / "recordings", task.name, 0, episode)
    return EpisodeRecorder(path, task, f"{task.name}-ep{episode}")


def _finish(cfg, run_dir: Path, env: AssemblyEnv, policy: SuccessorFeaturePolicy, tracker: RunTracker,
            wall_clock_s: float) -> dict[str, object]:  # fmt: skip
    """Final greedy evaluation (recorded if asked), ``eval.json``, ``summary.json`` and ``statistics.png``."""
    import json

    policy.epsilon = 0.0
    policy.return_successor = True
    results = []
    for ti, task in enumerate(env.tasks):
        recorder = _recorder(run_dir, task, None) if cfg.logger.record != "none" else None
        try:
            results.append(run_episode(env, policy, ti, gamma=float(cfg.agent.gamma), recorder=recorder))
        finally:
            if recorder is not None:
                recorder.close()
    final = summarize(results)
    (run_dir / "eval.json").write_text(
        json.dumps({"tasks": [r.as_dict() for r in results], "summary": {**final, "policy": "checkpoint"}}, indent=1)
        + "\n", encoding="utf-8",
    )  # fmt: skip
    solved = [int(m["train/solved_tasks"]) for m in tracker.metrics]
    best = max(solved)
    summary = {
        "episodes": len(solved),
        "n_tasks": len(env.tasks),
        "solved_at": {str(e): solved[e - 1] for e in (10, 50) if e <= len(solved)},
        "solved_last": solved[-1],
        "best": best,
        "best_episode": solved.index(best) + 1,
        "final_eval_solved": final["solved"],
        "wall_clock_s": round(wall_clock_s, 1),
        "seed": int(cfg.seed),
    }
    tracker.finish(summary)
    log.info("final greedy evaluation: solved %d/%d; best during training %d at episode %d",
             final["solved"], len(env.tasks), best, summary["best_episode"])  # fmt: skip
    return summary


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    train(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
