"""Running one episode of a policy on an :class:`~bbrl.env.AssemblyEnv`, step by step, with a record of it.

Shared by evaluation, the training loop's rollouts and the robot deploy loop, and the one
place that opens, fills and closes an episode's Rerun recording. The loop is explicit (not
``env.rollout``) because each step's decision data — the Q values and successor feature a
learned policy wrote into the tensordict, the backend's execution report — goes to the
recording and the step log. It reads only the tensordicts, never the env's Python state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from bbrl.env import OUTCOMES, AssemblyEnv, blocks_from_params
from bbrl.geometry import Block, Pose

if TYPE_CHECKING:
    from bbrl.recording import EpisodeRecorder
    from bbrl.world import EngineSettings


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

    @property
    def blocks(self) -> tuple[Block, ...]:
        """The placed blocks in order (as executed; as commanded where nothing was executed)."""
        return tuple(Block(str(p["shape"]), Pose(float(p["x"]), float(p["z"]), float(p["theta"])))
                     for p in self.placements)  # fmt: skip

    def stands(self, engine: EngineSettings) -> bool:
        """Solved, with a structure that stands in the engine at every step when its blocks are placed exactly."""
        from bbrl.certify import stands

        return self.solved and stands(self.blocks, engine)[0]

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


def commanded_block(td: TensorDictBase, action: int) -> Block:
    """The block that candidate ``action`` of this state places (decoded from ``candidate_params``)."""
    return blocks_from_params(td["candidate_params"][action : action + 1], 1)[0]


def _observed(td: TensorDictBase) -> tuple[Block, ...]:
    """The placed blocks of an observation, in placement order."""
    return blocks_from_params(td["blocks"], int(td["n_blocks"]))


def run_episode(
    env: AssemblyEnv,
    policy: Callable[[TensorDictBase], TensorDictBase],
    task_index: int,
    gamma: float = 0.9,
    max_steps: int | None = None,
    record_to: Path | None = None,
    recording_id: str = "",
    keep_transitions: bool = False,
    on_step: Callable[[StepRecord, TensorDictBase], None] | None = None,
) -> EpisodeResult:
    """Reset ``env`` on ``task_index`` and run ``policy`` until the episode ends.

    Everything it reads comes from the tensordicts the env returns (the commanded block from
    ``candidate_params``, the executed one from the next ``blocks``, the backend's report from
    ``execution_info``), so any env with these specs would do.

    Args:
        env: The environment.
        policy: Writes ``action`` (and optionally ``action_value``, ``successor``) into the tensordict.
        task_index: The task to run, an index into ``env.tasks``.
        gamma: Discount of ``EpisodeResult.discounted_return``.
        max_steps: Stop after this many steps (default: the task's ``max_blocks``).
        record_to: Write a Rerun recording of the episode to this ``.rrd`` file (closed at the end, also when
            the episode raises; then its last entry names the exception).
        recording_id: The recording's id in Rerun.
        keep_transitions: Keep each step's tensordict (root and ``next``) for a replay buffer.
        on_step: Called after every step with its record and tensordict (the deploy loop writes its JSONL there).
    """
    task = env.tasks[task_index]
    if record_to is None:
        return _run(env, policy, task_index, gamma, max_steps, None, keep_transitions, on_step)
    from bbrl.recording import EpisodeRecorder

    with EpisodeRecorder(record_to, task, recording_id or f"{task.name}-{record_to.stem}") as recorder:
        return _run(env, policy, task_index, gamma, max_steps, recorder, keep_transitions, on_step)


def _run(
    env: AssemblyEnv,
    policy: Callable[[TensorDictBase], TensorDictBase],
    task_index: int,
    gamma: float,
    max_steps: int | None,
    recorder: EpisodeRecorder | None,
    keep_transitions: bool,
    on_step: Callable[[StepRecord, TensorDictBase], None] | None,
) -> EpisodeResult:
    t0 = time.perf_counter()
    td = env.reset(TensorDict({"task_index": torch.tensor([task_index])}, batch_size=[]))
    task = env.tasks[task_index]
    limit = task.max_blocks if max_steps is None else max_steps
    steps: list[StepRecord] = []
    transitions: list[TensorDictBase] = []
    ret, disc = 0.0, 0.0
    outcome = OUTCOMES[int(td["outcome"])]
    n_blocks = int(td["n_blocks"])
    try:
        for step in range(limit):
            if not bool(td["action_mask"].any()):
                outcome = "dead_end"
                break
            ts = time.perf_counter()
            with torch.no_grad():
                td = policy(td)
            action = int(td["action"])
            command = commanded_block(td, action)
            prev_state, task_img, field_img = td["state"].numpy(), td["task"].numpy(), td["reward_field"].numpy()
            action_img = td["candidates"][action].numpy()
            q = td.get("action_value", None)
            q_valid = q[td["action_mask"]].float().numpy() if q is not None else None
            succ = td.get("successor", None)
            td = env.step(td)
            nxt = td["next"]
            reward = float(nxt["reward"])
            outcome = OUTCOMES[int(nxt["outcome"])]
            info = nxt["execution_info"]
            blocks = _observed(nxt)
            executed = None if outcome == "aborted" else blocks[-1]
            n_blocks = len(blocks)
            reason = nxt["collapse_reason"]
            rec = StepRecord(
                step=step,
                action=action,
                commanded=_block_dict(command),
                executed=_block_dict(executed),
                reward=reward,
                n_candidates=int(td["action_mask"].sum()),
                q_chosen=float(q[action]) if q is not None else None,
                seconds=time.perf_counter() - ts,
                info={**_plain(info), **({"env_collapse": reason} if reason else {})},
            )
            steps.append(rec)
            ret += reward
            disc += gamma**step * reward
            if keep_transitions:
                transitions.append(td.clone())
            if recorder is not None:
                frame = info.get("frame")
                recorder.log_step(step, blocks, prev_state, action_img, task_img, field_img, reward,
                                  chosen=executed,
                                  successor=succ.float().numpy() if succ is not None else None,
                                  q_values=q_valid, camera=frame,
                                  detected=blocks if "frame" in info else None)  # fmt: skip
            if on_step is not None:
                on_step(rec, td)
            td = env.step_mdp(td)
            if bool(nxt["done"]):
                break
    except Exception as exc:  # the recording names it; the caller decides
        if recorder is not None:
            recorder.log_outcome(len(steps), f"error ({type(exc).__name__}: {exc})", False, n_blocks)
        raise
    solved = outcome == "solved"
    if recorder is not None:
        recorder.log_outcome(len(steps), outcome, solved, n_blocks)
    return EpisodeResult(task.name, task_index, solved, n_blocks, ret, disc, outcome, steps,
                         time.perf_counter() - t0, transitions)  # fmt: skip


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
