"""``AssemblyEnv``: the construction task as a TorchRL environment (paper §4.1–4.2).

One step places one block. The action is an index into the padded set of feasible
placements of the current state; the observation carries the images the successor
features need and enough plain data (placed blocks, decoded candidates, the backend's
report) for planners, rollouts, recordings and the robot to turn an index into a placement
and to log what happened without access to the env. The commanded block of a step is
``candidate_params[action]``; the block as executed is the last row of the next
``blocks`` (unless the step was aborted).

Specs (``d = 64``, ``K = k_max``, ``B = block_capacity``)::

    observation:  state            float32 (d, d)      ψ(S) = Σ φ(A_i)
                  task             float32 (2, d, d)   ξ(T): obstacles, targets
                  reward_field     float32 (2, d, d)   w(T): ρ(T) and the reach weight (bbrl.features)
                  candidates       bool    (K, d, d)   φ of every feasible placement, zero-padded
                  action_mask      bool    (K,)        which candidate slots are real
                  candidate_params float64 (K, 4)      shape index, x, z, theta (degrees)
                  candidate_ends   bool    (K,)        placing it surely ends the episode (reaches every
                                                       target, or uses the last block of the budget)
                  candidate_reach  int64   (K,)        how many targets not yet reached it reaches (exact)
                  blocks           float64 (B, 4)      the placed blocks (same layout), zero-padded
                  n_blocks         int64   (1,)
                  targets_reached  int64   (1,)        how many targets are reached
                  n_targets        int64   (1,)
                  task_index       int64   (1,)        index into the env's task list
                  outcome          int64   (1,)        OUTCOMES code (0 running)
                  execution_info   non-tensor dict     the backend's ``Execution.info`` of the last step
                                                       (timings, offsets, camera frame...); ``{}`` after a reset
                  collapse_reason  non-tensor str      why the last step ended as a collapse; ``""`` otherwise
    action:       action           int64   ()          index into the candidates
    reward:       reward           float32 (1,)        r = ⟨φ(S, A), w(T)⟩ of the block as executed: the
                                                       field's cost over its area + B per target newly reached
    done:         done, terminated, truncated  bool (1,)

``terminated`` when every target is reached, when no feasible placement is left, when the
backend reports that the structure fell (a *collapse*: the engine of a noisy simulated
backend, or the robot's collapse detection), when the observed assembly leaves the space
or touches an obstacle (also a collapse), or when the backend aborts; ``truncated`` after ``max_blocks`` blocks.
The action set is the feasible placements that the backend also calls admissible
(:meth:`~bbrl.backend.Backend.admissible`: a robot cell drops those its gripper cannot reach).
``K`` must hold every feasible placement: a state with more raises
:class:`ActionSetOverflow` instead of silently dropping placements.

A reset picks the next task round-robin (or uniformly at random with
``task_order="random"``); a reset tensordict holding ``task_index`` picks that task.
``state_dict()`` / ``load_state_dict()`` (the module's, through ``get_extra_state``) hold
what decides the next episodes: the task-order RNG, the round-robin position and the
backend's :meth:`~bbrl.backend.Backend.state_dict` (its placement-noise RNG). Like any
module state, torchrl's ``EnvCreator`` copies it into the environments it creates.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from tensordict import NonTensorData, TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, NonTensor, Unbounded
from torchrl.envs import EnvBase

from bbrl import features
from bbrl import geometry as geo
from bbrl.assembly import Assembly, Physics
from bbrl.backend import ABORTED, Backend, Execution, SimBackend
from bbrl.features import FeatureSpec
from bbrl.geometry import SHAPE_NAMES, Block, Pose
from bbrl.placements import FeasibleSet
from bbrl.tasks import Task

#: Episode outcome codes (``outcome`` observation) and their names.
#: An observed block breaks a task rule when it reaches this far (block units) into an obstacle or out of
#: the construction space: twice the paper's placement noise (σ = 0.025), so that a block planned flush with
#: the space's wall or clear of an obstacle, and landed or seen just past it through noise, does not end
#: the episode.
RULE_TOL = 0.05
OUTCOMES = ("running", "solved", "dead_end", "max_blocks", "collapse", "aborted")
RUNNING, SOLVED, DEAD_END, MAX_BLOCKS, COLLAPSE, ABORTED_OUTCOME = range(6)
DEFAULT_K_MAX = 160


class ActionSetOverflow(RuntimeError):
    """A state has more feasible placements than the env's ``k_max`` slots."""


def block_params(blocks: list[Block] | tuple[Block, ...]) -> np.ndarray:
    """``(n, 4)`` float64 rows ``(shape index, x, z, theta)`` for blocks."""
    return np.array(
        [[SHAPE_NAMES.index(b.shape), b.pose.x, b.pose.z, b.pose.theta] for b in blocks], np.float64
    ).reshape(-1, 4)


def blocks_from_params(params: np.ndarray | torch.Tensor, n: int) -> tuple[Block, ...]:
    """Inverse of :func:`block_params` for the first ``n`` rows."""
    rows = params[:n].tolist() if isinstance(params, torch.Tensor) else np.asarray(params)[:n].tolist()
    return tuple(Block(SHAPE_NAMES[int(s)], Pose(float(x), float(z), float(t))) for s, x, z, t in rows)


class AssemblyEnv(EnvBase):
    """Block-by-block construction on a list of tasks; see the module docstring for the specs."""

    batch_locked = True

    def __init__(
        self,
        tasks: list[Task],
        backend: Backend | None = None,
        physics: Physics = Physics(),
        feature_spec: FeatureSpec = FeatureSpec(),
        k_max: int = DEFAULT_K_MAX,
        task_order: str = "round_robin",
        device: str | torch.device = "cpu",
        seed: int | None = None,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        if not tasks:
            raise ValueError("AssemblyEnv needs at least one task")
        if task_order not in ("round_robin", "random"):
            raise ValueError(f"task_order must be 'round_robin' or 'random', got {task_order!r}")
        self.tasks = list(tasks)
        self.backend = backend if backend is not None else SimBackend()
        self.physics = physics
        self.feature_spec = feature_spec
        self.k_max = int(k_max)
        self.task_order = task_order
        self.block_capacity = max(t.max_blocks for t in self.tasks)
        self._next_task = 0
        self._rng = np.random.default_rng(seed)
        self._task_images = [features.task_image(t, feature_spec) for t in self.tasks]
        self._reward_fields = [features.reward_field(t, feature_spec) for t in self.tasks]
        self._make_specs()
        # Current episode (python-side mirror of the observation).
        self.task_index = 0
        self.assembly = Assembly(self.tasks[0])
        self.feasible: FeasibleSet | None = None
        self.last_execution: Execution | None = None
        #: Why the last step ended as a collapse: "backend" (the backend saw it), "invalid", "unstable".
        self.last_collapse_reason: str | None = None
        self._state_img = np.zeros((feature_spec.size, feature_spec.size), np.float32)
        self._cand_imgs = np.zeros((0, feature_spec.size, feature_spec.size), bool)
        #: Seconds spent in the last step: feasible-set computation, rasterising, building tensors.
        self.last_timing = {"feasible_s": 0.0, "render_s": 0.0, "observe_s": 0.0}
        if seed is not None:
            self.set_seed(seed)

    def _make_specs(self) -> None:
        d, k, b = self.feature_spec.size, self.k_max, self.block_capacity
        n_t = max(len(t.targets) for t in self.tasks)
        dev = self.device
        self.observation_spec = Composite(
            state=Unbounded((d, d), dtype=torch.float32, device=dev),
            task=Unbounded((2, d, d), dtype=torch.float32, device=dev),
            reward_field=Unbounded((len(features.CHANNELS), d, d), dtype=torch.float32, device=dev),
            candidates=Binary(shape=(k, d, d), dtype=torch.bool, device=dev),
            action_mask=Binary(n=k, dtype=torch.bool, device=dev),
            # float64: poses must round-trip exactly (contacts are decided at 1e-6 block units).
            candidate_params=Unbounded((k, 4), dtype=torch.float64, device=dev),
            candidate_ends=Binary(n=k, dtype=torch.bool, device=dev),
            candidate_reach=Bounded(0, n_t, (k,), dtype=torch.int64, device=dev),
            blocks=Unbounded((b, 4), dtype=torch.float64, device=dev),
            n_blocks=Bounded(0, b, (1,), dtype=torch.int64, device=dev),
            targets_reached=Bounded(0, n_t, (1,), dtype=torch.int64, device=dev),
            n_targets=Bounded(1, n_t, (1,), dtype=torch.int64, device=dev),
            task_index=Bounded(0, len(self.tasks) - 1, (1,), dtype=torch.int64, device=dev),
            outcome=Bounded(0, len(OUTCOMES) - 1, (1,), dtype=torch.int64, device=dev),
            execution_info=NonTensor(shape=(), example_data={}, device=dev),
            collapse_reason=NonTensor(shape=(), example_data="", device=dev),
            device=dev,
        )
        self.action_spec = Categorical(n=k, shape=(), dtype=torch.int64, device=dev)
        self.reward_spec = Unbounded((1,), dtype=torch.float32, device=dev)
        self.full_done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(1,), dtype=torch.bool, device=dev),
            device=dev,
        )

    @property
    def task_images(self) -> torch.Tensor:
        """ξ(T) of every task, ``(n_tasks, 2, d, d)`` float32 (the ``task`` observation, by ``task_index``)."""
        return torch.from_numpy(np.stack(self._task_images))

    @property
    def reward_fields(self) -> torch.Tensor:
        """w(T) of every task, ``(n_tasks, 2, d, d)`` float32 (the ``reward_field`` observation, by ``task_index``)."""
        return torch.from_numpy(np.stack(self._reward_fields))

    def get_extra_state(self) -> dict[str, object]:
        """What decides the next episodes (part of ``state_dict()``): task order and the backend's state."""
        return {
            "rng": self._rng.bit_generator.state,
            "next_task": self._next_task,
            "backend": self.backend.state_dict(),
        }

    def set_extra_state(self, state: dict[str, object]) -> None:
        """Restore :meth:`get_extra_state` (called by ``load_state_dict()``)."""
        self._rng.bit_generator.state = state["rng"]
        self._next_task = int(state["next_task"])  # type: ignore[call-overload]
        self.backend.load_state_dict(state["backend"])  # type: ignore[arg-type]

    # ------------------------------------------------------------------ TorchRL API
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        self.backend.seed(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "task_index" in tensordict.keys():
            idx = int(tensordict.get("task_index").reshape(-1)[0])
            if not 0 <= idx < len(self.tasks):
                raise IndexError(f"task_index {idx} out of range for {len(self.tasks)} tasks")
        elif self.task_order == "random":
            idx = int(self._rng.integers(len(self.tasks)))
        else:
            idx = self._next_task
            self._next_task = (self._next_task + 1) % len(self.tasks)
        self.task_index = idx
        task = self.tasks[idx]
        self.last_execution = None
        self.last_collapse_reason = None
        self.assembly = Assembly(task, tuple(self.backend.reset(task)))
        self._state_img = features.state_image(self.assembly.polygons, self.feature_spec)
        self._update_feasible()
        out = self._observation(RUNNING)
        out.update(self._done(False, False))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        idx = int(tensordict.get("action").reshape(-1)[0])
        assert self.feasible is not None
        if not 0 <= idx < len(self.feasible):
            raise ValueError(
                f"action {idx} is masked: the state has {len(self.feasible)} feasible placements "
                f"(task {self.tasks[self.task_index].name}, {len(self.assembly)} blocks)"
            )
        command = self.feasible.candidates.placement(idx).block
        task = self.tasks[self.task_index]
        ex = self.backend.execute(task, self.assembly.blocks, command)
        self.last_execution = ex
        if ex.status == ABORTED or ex.executed is None:
            self.feasible = FeasibleSet(self.feasible.candidates.subset(np.zeros(0, np.int64)), 0, 0, 0)
            self._cand_imgs = self._cand_imgs[:0]
            return self._finish(0.0, ABORTED_OUTCOME, terminated=True)
        exact = ex.executed == command and ex.blocks == (*self.assembly.blocks, command)
        if exact:
            img = self._cand_imgs[idx]
            self._state_img = self._state_img + img
        else:
            img = features.rasterize(ex.executed.polygon[None], self.feature_spec)[0]
            self._state_img = features.state_image(Assembly(task, ex.blocks).polygons, self.feature_spec)
        before = self.assembly.reached()
        self.assembly = Assembly(task, ex.blocks)
        newly = int((self.assembly.reached() & ~before).sum())
        reward = float(features.rewards(img[None], self._reward_fields[self.task_index], [newly])[0])
        self.last_collapse_reason = str(ex.info.get("collapse_reason", "backend")) if ex.collapsed else None
        if not exact and not ex.collapsed:
            self.last_collapse_reason = self._observed_state_problem()
        if self.last_collapse_reason is not None:
            self.feasible = FeasibleSet(self.feasible.candidates.subset(np.zeros(0, np.int64)), 0, 0, 0)
            self._cand_imgs = self._cand_imgs[:0]
            return self._finish(reward, COLLAPSE, terminated=True)
        self._update_feasible()
        if self.assembly.solved():  # a target must lie in or on a block: no contact tolerance here
            return self._finish(reward, SOLVED, terminated=True)
        if len(self.feasible) == 0:
            return self._finish(reward, DEAD_END, terminated=True)
        if len(self.assembly) >= task.max_blocks:
            return self._finish(reward, MAX_BLOCKS, truncated=True)
        return self._finish(reward, RUNNING)

    # ------------------------------------------------------------------ helpers
    def _observed_state_problem(self) -> str | None:
        """Why an observed (non-exact) assembly breaks the task: ``"outside"``, ``"obstacle"``, or ``None``.

        Whether it stands is the backend's judgement (the rigid-body engine, or the robot's
        collapse detection), reported as ``Execution.collapsed``: re-running RBE on a noisy
        observation would call blocks that stand unstable. Only the task's own rules are
        checked here: not out of the space, nor into an obstacle, by more than ``RULE_TOL``.
        """
        polys = self.assembly.polygons
        obstacles = self.assembly.task.obstacle_polygons
        if len(obstacles) and (geo.separation(polys, obstacles) < -RULE_TOL).any():
            return "obstacle"
        if not geo.inside_space(polys, RULE_TOL).all():
            return "outside"
        return None

    def _update_feasible(self) -> None:
        t0 = time.perf_counter()
        fs = self.assembly.feasible(self.physics)
        # the hot path: decode the candidates into blocks only for a backend that can refuse some
        if len(fs) and type(self.backend).admissible is not Backend.admissible:
            cands = fs.candidates
            keep = self.backend.admissible(
                self.assembly.task, self.assembly.blocks, tuple(cands.placement(i).block for i in range(len(cands)))
            )
            if keep is not None:
                keep = np.asarray(keep, bool).reshape(-1)
                if keep.shape != (len(cands),):
                    raise ValueError(
                        f"{type(self.backend).__name__}.admissible returned {keep.shape[0]} entries "
                        f"for {len(cands)} candidates"
                    )
                fs = FeasibleSet(cands.subset(np.flatnonzero(keep)), fs.n_enumerated, fs.n_valid,
                                 fs.n_solver_failures)  # fmt: skip
        t1 = time.perf_counter()
        if len(fs) > self.k_max:
            raise ActionSetOverflow(
                f"task {self.assembly.task.name} with {len(self.assembly)} blocks has {len(fs)} feasible "
                f"placements, more than k_max = {self.k_max}; raise env.k_max (no placement is dropped silently)"
            )
        self.feasible = fs
        self._cand_imgs = features.rasterize(fs.candidates.polygon, self.feature_spec)
        self.last_timing["feasible_s"] = t1 - t0
        self.last_timing["render_s"] = time.perf_counter() - t1

    def _finish(self, reward: float, outcome: int, terminated: bool = False, truncated: bool = False) -> TensorDict:
        out = self._observation(outcome)
        out.set("reward", torch.tensor([reward], dtype=torch.float32, device=self.device))
        out.update(self._done(terminated, truncated))
        return out

    def _done(self, terminated: bool, truncated: bool) -> dict[str, torch.Tensor]:
        dev = self.device
        return {
            "done": torch.tensor([terminated or truncated], device=dev),
            "terminated": torch.tensor([terminated], device=dev),
            "truncated": torch.tensor([truncated], device=dev),
        }

    def _observation(self, outcome: int) -> TensorDict:
        t0 = time.perf_counter()
        d, k, b = self.feature_spec.size, self.k_max, self.block_capacity
        fs = self.feasible
        n_c = 0 if fs is None else len(fs)
        cands = torch.zeros((k, d, d), dtype=torch.bool)
        cands[:n_c] = torch.from_numpy(self._cand_imgs[:n_c])
        mask = torch.zeros(k, dtype=torch.bool)
        mask[:n_c] = True
        # Keep the action spec's mask in step with the state, so that rand_action() (and so
        # check_env_specs and rollouts without a policy) draw feasible placements only.
        self.action_spec.update_mask(mask if n_c else None)
        cparams = torch.zeros((k, 4), dtype=torch.float64)
        ends = torch.zeros(k, dtype=torch.bool)
        reach = torch.zeros(k, dtype=torch.int64)
        if n_c:
            c = fs.candidates
            cparams[:n_c] = torch.from_numpy(np.concatenate([c.shape[:, None], c.pose], 1))
            e, r = self.assembly.candidate_ends_and_reach(c.polygon)
            ends[:n_c], reach[:n_c] = torch.from_numpy(e), torch.from_numpy(r)
        blocks = torch.zeros((b, 4), dtype=torch.float64)
        nb = len(self.assembly)
        blocks[:nb] = torch.from_numpy(block_params(self.assembly.blocks)[:b])
        reached = int(self.assembly.reached().sum())
        task = self.tasks[self.task_index]
        out = TensorDict(
            {
                "state": torch.from_numpy(self._state_img.copy()),
                "task": torch.from_numpy(self._task_images[self.task_index]),
                "reward_field": torch.from_numpy(self._reward_fields[self.task_index]),
                "candidates": cands,
                "action_mask": mask,
                "candidate_params": cparams,
                "candidate_ends": ends,
                "candidate_reach": reach,
                "blocks": blocks,
                "n_blocks": torch.tensor([nb], dtype=torch.int64),
                "targets_reached": torch.tensor([reached], dtype=torch.int64),
                "n_targets": torch.tensor([len(task.targets)], dtype=torch.int64),
                "task_index": torch.tensor([self.task_index], dtype=torch.int64),
                "outcome": torch.tensor([outcome], dtype=torch.int64),
                "execution_info": NonTensorData(dict(self.last_execution.info) if self.last_execution else {}),
                "collapse_reason": NonTensorData(self.last_collapse_reason or ""),
            },
            batch_size=self.batch_size,
            device=self.device,
        )
        self.last_timing["observe_s"] = time.perf_counter() - t0
        return out
