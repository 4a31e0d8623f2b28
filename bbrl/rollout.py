"""Running one episode of a policy on an :class:`~bbrl.env.AssemblyEnv`, step by step, with a record of it.

Shared by evaluation, the training loop's greedy rollouts and the robot deploy loop. The
loop is explicit (not ``env.rollout``) because each step's decision data — the Q values
and successor feature a learned policy wrote into the tensordict, the backend's
execution report — goes to the recording and the step log.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from bbrl.env import OUTCOMES, AssemblyEnv


@dataclass
class StepRecord:
    """One step: what was commanded, what the backend reported, what it earned."""

    step: int
    action: int
    commanded: dict[str, float | str]
    executed: dict[str, float | str] | None
    reward: float
    n_candidates: int
    q_chosen: float | None
    seconds: float
    info: dict[str, object] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {
            "step": self.step,
            "action": self.action,
            "commanded": self.commanded,
            "executed": self.executed,
            "reward": self.reward,
            "n_candidates": self.n_candidates,
            "q_chosen": self.q_chosen,
            "seconds": round(self.seconds, 4),
            **({"info": self.info} if self.info else {}),
        }


@dataclass
class EpisodeResult:
    """The outcome of one episode on one task."""

    task: str
    task_index: int
    solved: bool
    n_blocks: int
    ret: float
    discounted_return: float
    outcome: str
    steps: list[StepRecord]
    seconds: float
    transitions: list[TensorDictBase] = field(default_factory=list, repr=False)

    @property
    def placements(self) -> list[dict[str, float | str]]:
        return [s.executed or s.commanded for s in self.steps]

    def as_dict(self) -> dict[str, object]:
        return {
            "task": self.task,
            "solved": self.solved,
            "n_blocks": self.n_blocks,
            "return": round(self.ret, 6),
            "discounted_return": round(self.discounted_return, 6),
            "outcome": self.outcome,
            "seconds": round(self.seconds, 3),
            "placements": self.placements,
        }


def _block_dict(block) -> dict[str, float | str] | None:
    if block is None:
        return None
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in block.as_dict().items()}


def _plain(info: dict[str, object]) -> dict[str, object]:
    """JSON-friendly copy of a backend's info (arrays such as camera frames are dropped)."""
    out: dict[str, object] = {}
    for k, v in info.items():
        if isinstance(v, (np.ndarray, torch.Tensor)) and getattr(v, "size", 0) and np.size(v) > 16:
            continue
        if isinstance(v, np.generic):
            v = v.item()
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        out[k] = v
    return out


def run_episode(
    env: AssemblyEnv,
    policy: Callable[[TensorDictBase], TensorDictBase],
    task_index: int,
    gamma: float = 0.9,
    max_steps: int | None = None,
    recorder=None,
    keep_transitions: bool = False,
    on_step: Callable[[StepRecord, TensorDictBase], None] | None = None,
) -> EpisodeResult:
    """Reset ``env`` on ``task_index`` and run ``policy`` until the episode ends.

    ``recorder`` (a :class:`bbrl.recording.EpisodeRecorder`) receives every step;
    ``keep_transitions`` keeps each step's tensordict (root and ``next``) for a replay buffer;
    ``on_step`` is called after every step (the deploy loop writes its JSONL there).
    """
    t0 = time.perf_counter()
    td = env.reset(TensorDict({"task_index": torch.tensor([task_index])}, batch_size=[]))
    task = env.tasks[task_index]
    limit = task.max_blocks if max_steps is None else max_steps
    steps: list[StepRecord] = []
    transitions: list[TensorDictBase] = []
    ret, disc = 0.0, 0.0
    outcome = OUTCOMES[int(td["outcome"])]
    for step in range(limit):
        if not bool(td["action_mask"].any()):
            outcome = "dead_end"
            break
        ts = time.perf_counter()
        with torch.no_grad():
            td = policy(td)
        action = int(td["action"])
        command = env.feasible.candidates.placement(action).block
        prev_state, task_img, field_img = td["state"].numpy(), td["task"].numpy(), td["reward_field"].numpy()
        action_img = td["candidates"][action].numpy()
        q = td.get("action_value", None)
        q_valid = q[td["action_mask"]].float().numpy() if q is not None else None
        succ = td.get("successor", None)
        td = env.step(td)
        nxt = td["next"]
        reward = float(nxt["reward"])
        ex = env.last_execution
        rec = StepRecord(
            step=step,
            action=action,
            commanded=_block_dict(command),
            executed=_block_dict(ex.executed) if ex is not None else None,
            reward=reward,
            n_candidates=int(td["action_mask"].sum()),
            q_chosen=float(q[action]) if q is not None else None,
            seconds=time.perf_counter() - ts,
            info={**(_plain(ex.info) if ex is not None else {}),
                  **({"env_collapse": env.last_collapse_reason} if env.last_collapse_reason else {})},
        )  # fmt: skip
        steps.append(rec)
        ret += reward
        disc += gamma**step * reward
        if keep_transitions:
            transitions.append(td.clone())
        if recorder is not None:
            frame = ex.info.get("frame") if ex is not None else None
            detected = ex.blocks if (ex is not None and "frame" in ex.info) else None
            recorder.log_step(step, env.assembly.blocks, prev_state, action_img, task_img, field_img, reward,
                              chosen=ex.executed if ex is not None else command,
                              successor=succ.float().numpy() if succ is not None else None,
                              q_values=q_valid, camera=frame, detected=detected)  # fmt: skip
        if on_step is not None:
            on_step(rec, td)
        outcome = OUTCOMES[int(nxt["outcome"])]
        td = env.step_mdp(td)
        if bool(nxt["done"]):
            break
    solved = outcome == "solved"
    result = EpisodeResult(task.name, task_index, solved, len(env.assembly), ret, disc, outcome, steps,
                           time.perf_counter() - t0, transitions)  # fmt: skip
    if recorder is not None:
        recorder.log_outcome(len(steps), outcome, solved, len(env.assembly))
    return result


def summarize(results: list[EpisodeResult]) -> dict[str, object]:
    """Totals over episodes: solved count, mean blocks (solved ones), mean return, time."""
    solved = [r for r in results if r.solved]
    return {
        "solved": len(solved),
        "total": len(results),
        "mean_blocks_solved": round(float(np.mean([r.n_blocks for r in solved])), 3) if solved else None,
        "mean_blocks": round(float(np.mean([r.n_blocks for r in results])), 3) if results else None,
        "mean_return": round(float(np.mean([r.ret for r in results])), 4) if results else None,
        "outcomes": {o: sum(r.outcome == o for r in results) for o in OUTCOMES if any(r.outcome == o for r in results)},
        "seconds": round(sum(r.seconds for r in results), 2),
    }


def result_table(results: list[EpisodeResult]) -> str:
    lines = [f"{'task':22s} {'solved':>6s} {'blocks':>6s} {'return':>8s} {'outcome':>10s} {'s':>7s}"]
    for r in results:
        lines.append(f"{r.task:22s} {r.solved!s:>6s} {r.n_blocks:6d} {r.ret:8.3f} {r.outcome:>10s} {r.seconds:7.2f}")
    return "\n".join(lines)


def recording_path(directory: Path, result_task: str, trial: int, episode: int | None = None) -> Path:
    stem = result_task if episode is None else f"ep{episode:03d}_{result_task}"
    return directory / f"{stem}_trial{trial}.rrd"
