"""Replay of compact transitions, and the per-target-period cache of ``A'`` (Algorithm 1's target argmax).

A stored transition holds what the loss needs and nothing it can rebuild cheaply:

==================  =======================  ==========
key                 dtype / shape            bytes
==================  =======================  ==========
state               uint8 (d, d)             4096
action_image        bool (d, d)              4096
target_image        float16 (2, d, d)        16384
discount            float32 ()               4
next_state          uint8 (d, d)             4096
next_params         float32 (K, 4)           2560
next_ends           bool (K,)                160
next_reach          int8 (K,)                160
action_ends         bool ()                  1
action_reach        int8 ()                  1
next_n              int64 ()                 8
task_index          int64 ()                 8
terminal, reward    bool (), float32 ()      5
return_image        float16 (2, d, d)        16384  (only with ``returns``)
==================  =======================  ==========

(``d = 64``, ``K = k_max = 160``: 31.6 kB a transition, 48 kB with ``return_image``.) ``target_image`` and ``discount``
hold the n-step part of the target (``φ(S, A)`` and ``γ`` for the one-step target), both
channels of φ (:mod:`bbrl.features`). The next state's candidate set is
kept as placement parameters and rasterised only when ``A'`` must be recomputed, instead of
``K`` images (655 kB as bool). Task images and reward fields are looked up by
``task_index``; ``*_ends`` say whether an action surely ends the episode (the env's
``candidate_ends``), ``*_reach`` how many targets it newly reaches (``candidate_reach``).
Outside the TorchRL buffer, ``next_action`` ``(capacity, d, d)`` bool, ``next_action_ends``,
``next_action_reach`` and ``cache_version`` ``(capacity,)`` hold ``φ(A')``, whether ``A'`` ends
the episode, how many targets it reaches, and the target-network version it was computed
with (4 kB a slot).

``A'`` is computed once per stored next state per target period: a new transition comes
with the rollout's own greedy choice at ``S'`` — the rollout ran with the network that is
the target until the next update, so that choice *is* the target argmax — and a sampled
transition whose cache is stale is recomputed in one batched pass over all candidates of
all stale next states in the batch (duplicates of the same ``S'`` share one computation).

**Prioritised draws** (``priority_alpha > 0``; Schaul et al. 2016, proportional variant): slot ``i``
is drawn with probability ``P(i) = p_i^α / Σ_k p_k^α``, where ``p_i`` is the absolute error in ``Q``
units, ``|⟨Ψθ(S, A, T) − Y, w(T)⟩| + priority_eps``, of the last time the transition was in a batch
(:meth:`TransitionReplay.update_priority`); a new transition gets the largest priority seen so far,
so it is drawn soon after it is stored. Each draw carries the importance weight
``(P_min / P(i))^β`` (``weight``: 1 for the least likely slot, less for the likelier ones), which
the loss applies per sample. ``priority_alpha = 0`` is the uniform replay of Algorithm 1 (weights 1).
"""

from __future__ import annotations

import hashlib

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from bbrl.env import DEAD_END
from bbrl.features import FeatureSpec, action_features, rasterize_params


def windows(n: int, n_step: int, explored: torch.Tensor | None = None) -> torch.Tensor:
    """Length ``m_t`` of each step's n-step window in an episode of ``n`` steps.

    ``m_t = min(n_step, n - t)``, cut before the first exploratory action after ``t``: the
    window sums the rewards of the actions that the greedy policy (whose value the target
    estimates) would also have taken, and bootstraps from the state where it would have
    deviated (Watkins' Q(λ) cut). The action at ``t`` itself may be exploratory: Q(S, A) is
    defined for any A. ``explored[t]``: step ``t``'s action was not the greedy one.
    """
    m = torch.clamp(n - torch.arange(n), max=int(n_step))
    if explored is None:
        return m
    for t in range(n):
        for k in range(1, int(m[t])):
            if bool(explored[t + k]):
                m[t] = k
                break
    return m


def compact(
    transitions: list[TensorDictBase],
    n_step: int = 1,
    gamma: float = 0.9,
    dead_end_future: torch.Tensor | None = None,
    on_policy: bool = True,
    returns: bool = False,
    focus: torch.Tensor | None = None,
) -> tuple[TensorDict, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Stored form of one episode's env transitions, and ``φ(A')`` (its ``ends``, ``reach``) of the greedy choices.

    ``transitions[t]`` is the env tensordict of step ``t`` (root and ``next``), as kept by
    :func:`bbrl.rollout.run_episode`. With ``n_step = m`` a transition bootstraps from the
    state ``m_t`` steps later (:func:`windows`: at most ``m``, not past the episode's end, and
    not past the first exploratory action after ``t``, when the tensordicts carry the policy's
    ``greedy_action``): ``target_image`` is ``Σ_{k<m_t} γ^k φ(S_{t+k}, A_{t+k})``, ``discount`` is
    ``γ^{m_t}`` and the ``next_*`` fields describe ``S_{t+m_t}``; ``n_step = 1`` is Algorithm 1's
    one-step target. Step ``t + m_t``'s ``greedy_action`` is the rollout's greedy choice at
    ``S_{t+m_t}``.

    ``on_policy=False`` (a relabelled episode, :mod:`bbrl.hindsight`: its actions were chosen for
    another task, so none is known to be greedy for this one): one-step windows, and no
    rollout choice is offered as ``A'`` (it is computed by the target network when sampled).

    ``focus``: each transition's target field ``G`` ``(n, d, d)`` for φ's reach channel with
    ``reach_at="target"`` (:func:`bbrl.features.action_features`); ``None``: spread over the block.

    ``dead_end_future``: when given and the episode ended in a dead end, the future it cut
    short is charged. Every transition whose window reaches the end gets
    ``γ^m · dead_end_future`` added to its target (see :meth:`TransitionReplay.dead_end_future`).
    Without it a dead end, like a solved task, ends the costs, and a policy learns to trap itself.

    ``returns=True`` also stores ``return_image``, the episode's own discounted successor features
    from ``t`` to its end, ``Σ_{k ≥ 0} γ^k φ(S_{t+k}, A_{t+k})`` (with the dead-end charge when
    given): the successor features of a trajectory that was actually built from ``(S_t, A_t)``,
    whose value ``⟨·, w⟩`` bounds ``Q*(S_t, A_t)`` from below in a deterministic world
    (:class:`bbrl.loss.SuccessorFeatureLoss`, ``return_bound``).
    """
    n = len(transitions)
    td = torch.stack(transitions)
    action = td["action"].reshape(n)
    cands = td["candidates"]
    rows = torch.arange(n)
    acts = cands[rows, action]
    reach = td["candidate_reach"][rows, action] if "candidate_reach" in td.keys() else torch.zeros(n, dtype=torch.int64)
    explored = (td["greedy_action"].reshape(n) != action) if "greedy_action" in td.keys() else None
    if not on_policy:
        explored = torch.ones(n, dtype=torch.bool)
    m = windows(n, n_step, explored)  # steps until the bootstrap state
    last = rows + m - 1  # the step whose "next" is the bootstrap state
    weights = torch.zeros(n, n)
    for t in range(n):
        for k in range(int(m[t])):
            weights[t, t + k] = gamma**k
    phi = action_features(acts, reach, focus)
    target = torch.einsum("ts,scij->tcij", weights, phi)
    dead_end = (
        dead_end_future is not None and "outcome" in td["next"].keys() and int(td["next", "outcome"][-1]) == DEAD_END
    )
    if dead_end:
        reaches_end = last == n - 1
        target[reaches_end, 0] += (gamma ** m[reaches_end].float())[:, None, None] * dead_end_future
    extra = {}
    if returns:
        to_end = rows[None, :] - rows[:, None]  # s - t
        tail = torch.where(to_end >= 0, float(gamma) ** to_end.clamp(min=0).float(), torch.zeros(()))
        ret = torch.einsum("ts,scij->tcij", tail, phi)
        if dead_end:
            ret[:, 0] += (float(gamma) ** (n - rows).float())[:, None, None] * dead_end_future
        extra["return_image"] = ret.to(torch.float16)
    out = TensorDict(
        {
            "state": td["state"].round().clamp(0, 255).to(torch.uint8),
            "action_image": acts,
            "action_ends": td["candidate_ends"][rows, action],
            "action_reach": reach.to(torch.int8),
            "target_image": target.to(torch.float16),
            "discount": torch.tensor([gamma ** int(k) for k in m], dtype=torch.float32),
            "next_state": td["next", "state"][last].round().clamp(0, 255).to(torch.uint8),
            "next_params": td["next", "candidate_params"][last].float(),
            "next_ends": td["next", "candidate_ends"][last],
            "next_reach": _next_reach(td, last),
            "next_n": td["next", "action_mask"][last].sum(-1).reshape(n),
            "task_index": td["task_index"].reshape(n),
            "terminal": td["next", "done"][last].reshape(n),
            "reward": td["next", "reward"].reshape(n),
            **extra,
        },
        batch_size=[n],
    )
    greedy_next = torch.zeros((n, *cands.shape[-2:]), dtype=torch.bool)
    greedy_ends = torch.zeros(n, dtype=torch.bool)
    greedy_reach = torch.zeros(n, dtype=torch.float32)
    if "greedy_action" in td.keys() and on_policy:
        g = td["greedy_action"].reshape(n)
        has = last + 1 < n
        nxt = (last + 1)[has]
        greedy_next[has] = cands[nxt, g[nxt]]
        greedy_ends[has] = td["candidate_ends"][nxt, g[nxt]]
        if "candidate_reach" in td.keys():
            greedy_reach[has] = td["candidate_reach"][nxt, g[nxt]].float()
    return out, greedy_next, greedy_ends, greedy_reach


def _next_reach(td: TensorDictBase, last: torch.Tensor) -> torch.Tensor:
    if "candidate_reach" in td["next"].keys():
        return td["next", "candidate_reach"][last].to(torch.int8)
    return torch.zeros(td["next", "candidate_ends"][last].shape, dtype=torch.int8)


def _key(state: torch.Tensor, params: torch.Tensor, n: int, task: int) -> bytes:
    h = hashlib.blake2b(digest_size=16)
    h.update(int(task).to_bytes(4, "little"))
    h.update(state.numpy().tobytes())
    h.update(params[:n].numpy().tobytes())
    return h.digest()


class TransitionReplay:
    """Replay of compact transitions (uniform or prioritised) with the ``A'`` cache (see the module docstring)."""

    def __init__(self, capacity: int, batch_size: int, spec: FeatureSpec, seed: int = 0, n_step: int = 1,
                 gamma: float = 0.9, dead_end_cost: bool = False, task_images: torch.Tensor | None = None,
                 reward_fields: torch.Tensor | None = None, returns: bool = False, priority_alpha: float = 0.0,
                 priority_beta: float = 0.0, priority_eps: float = 0.01) -> None:  # fmt: skip
        self.capacity = int(capacity)
        if priority_alpha < 0 or not 0 <= priority_beta <= 1 or priority_eps <= 0:
            raise ValueError(
                f"replay priorities need priority_alpha >= 0, 0 <= priority_beta <= 1 and priority_eps > 0, got "
                f"{priority_alpha}, {priority_beta}, {priority_eps}"
            )
        self.priority_alpha, self.priority_beta = float(priority_alpha), float(priority_beta)
        self.priority_eps = float(priority_eps)
        self.priority = torch.ones(self.capacity, dtype=torch.float64)  # p_i (see the module docstring)
        self.max_priority = 1.0
        self.returns = bool(returns)  # store each transition's episode return image (compact's ``returns``)
        self.dead_end_cost = bool(dead_end_cost)
        self.n_step = int(n_step)
        self.gamma = float(gamma)
        self.spec = spec
        self.generator = torch.Generator().manual_seed(int(seed))
        self.batch_size = int(batch_size)
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(self.capacity), generator=self.generator)
        d = spec.size
        self.next_action = torch.zeros((self.capacity, d, d), dtype=torch.bool)
        self.next_action_ends = torch.zeros(self.capacity, dtype=torch.bool)
        self.next_action_reach = torch.zeros(self.capacity, dtype=torch.float32)
        self.cache_version = torch.full((self.capacity,), -1, dtype=torch.int64)
        self.recomputed = 0  # how many A' were recomputed (statistics)
        self.candidates_evaluated = 0
        # The task table that ``task_index`` indexes: the env's tasks, then the relabelled ones (add_task).
        self._task_images = task_images.clone() if task_images is not None else torch.zeros(0, 2, d, d)
        self._reward_fields = reward_fields.clone() if reward_fields is not None else torch.zeros(0, 2, d, d)
        self.n_tasks = len(self._task_images)

    @property
    def task_images(self) -> torch.Tensor:
        """ξ(T) of every task a stored transition may name, ``(n_tasks, 2, d, d)``."""
        return self._task_images[: self.n_tasks]

    @property
    def reward_fields(self) -> torch.Tensor:
        """w(T) of every task a stored transition may name, ``(n_tasks, 2, d, d)``."""
        return self._reward_fields[: self.n_tasks]

    def add_task(self, task_image: torch.Tensor, reward_field: torch.Tensor) -> int:
        """Add a task (a relabelled one) to the table; returns its ``task_index``."""
        if self.n_tasks == len(self._task_images):  # grow by doubling
            grow = max(16, self.n_tasks)
            self._task_images = torch.cat([self._task_images, self._task_images.new_zeros(grow, *task_image.shape)])
            self._reward_fields = torch.cat(
                [self._reward_fields, self._reward_fields.new_zeros(grow, *reward_field.shape)]
            )
        self._task_images[self.n_tasks] = task_image
        self._reward_fields[self.n_tasks] = reward_field
        self.n_tasks += 1
        return self.n_tasks - 1

    def __len__(self) -> int:
        return len(self.buffer)

    def dead_end_future(self, remaining: int) -> torch.Tensor:
        """The discounted future of ``remaining`` blocks spread evenly over the construction space.

        Each block is a uniform image of one unit block's pixel mass, so ``⟨·, ρ⟩`` charges it
        ``mean(G) − C`` per block: about the cost of a block placed far from every target. A dead
        end then costs what running out of blocks costs, not less.
        """
        d = self.spec.size
        per_block = torch.full((d, d), self.spec.pixels_per_unit_area / d**2)
        return per_block * sum(self.gamma**j for j in range(max(int(remaining), 0)))

    def add_episode(
        self, transitions: list[TensorDictBase], version: int, max_blocks: int | None = None, on_policy: bool = True
    ) -> torch.Tensor:
        """Store an episode's transitions; their ``A'`` is the rollout's greedy choice, valid for ``version``.

        With ``max_blocks`` given and ``dead_end_cost`` on, a dead end is charged the unused budget.
        ``on_policy=False`` for a relabelled episode (see :func:`compact`).
        """
        if not transitions:
            return torch.zeros(0, dtype=torch.int64)
        future = None
        if self.dead_end_cost and max_blocks is not None:
            future = self.dead_end_future(int(max_blocks) - int(transitions[-1]["next", "n_blocks"]))
        focus = None
        if self.spec.reach_at == "target":  # φ's reach channel at the targets of each transition's task
            rows = torch.stack([t["task_index"].reshape(()) for t in transitions])
            focus = self._task_images[rows, 1]
        data, greedy_next, greedy_ends, greedy_reach = compact(transitions, self.n_step, self.gamma, future,
                                                               on_policy=on_policy, returns=self.returns,
                                                               focus=focus)  # fmt: skip
        idx = self.buffer.extend(data)
        self.priority[idx] = self.max_priority
        self.next_action[idx] = greedy_next
        self.next_action_ends[idx] = greedy_ends
        self.next_action_reach[idx] = greedy_reach
        # A transition whose bootstrap state has no rollout choice (the episode was cut short
        # there) is recomputed when sampled; a terminal one needs none.
        known = data["terminal"].clone()
        known |= greedy_next.flatten(1).any(1)
        self.cache_version[idx] = torch.where(known, version, -1)
        return idx

    @property
    def prioritized(self) -> bool:
        return self.priority_alpha > 0

    def sample(self, size: int | None = None) -> TensorDictBase:
        """A sample (with replacement) of ``size`` transitions (default: the batch size), with ``weight``.

        Uniform with weights 1, or prioritised (see the module docstring).
        """
        size = self.batch_size if size is None else int(size)
        if not self.prioritized:
            batch = self.buffer.sample(size)
            batch["weight"] = torch.ones(size)
            return batch
        p = self.probabilities()
        index = torch.multinomial(p, size, replacement=True, generator=self.generator)
        batch = self.buffer.storage.get(index)
        batch["index"] = index
        batch["weight"] = (p.min() / p[index]).pow(self.priority_beta).float()
        return batch

    def probabilities(self) -> torch.Tensor:
        """``P(i)`` of every stored slot under prioritised draws (``p_i^α / Σ p^α``)."""
        n = len(self)
        if n == 0:
            raise RuntimeError("TransitionReplay.sample: the buffer is empty")
        p = self.priority[:n].pow(self.priority_alpha)
        return p / p.sum()

    def update_priority(self, index: torch.Tensor, error: torch.Tensor) -> None:
        """Set the priorities of the slots ``index`` from their absolute errors in Q units (last write wins)."""
        p = error.detach().abs().double().reshape(-1) + self.priority_eps
        self.priority[index.reshape(-1)] = p
        self.max_priority = max(self.max_priority, float(p.max()))

    def refresh(self, batch: TensorDictBase, loss, version: int, task_images: torch.Tensor,
                reward_fields: torch.Tensor, chunk: int = 256) -> int:  # fmt: skip
        """Recompute ``A'`` with the target network for the batch's stale, non-terminal samples.

        Returns how many distinct next states were recomputed.
        """
        index = batch["index"]
        stale = (self.cache_version[index] != version) & ~batch["terminal"]
        if not bool(stale.any()):
            return 0
        todo: dict[bytes, list[int]] = {}
        for i in torch.nonzero(stale).reshape(-1).tolist():
            k = _key(
                batch["next_state"][i], batch["next_params"][i], int(batch["next_n"][i]), int(batch["task_index"][i])
            )
            todo.setdefault(k, []).append(i)
        firsts = [rows[0] for rows in todo.values()]
        cand_imgs, cand_ends, cand_reach = [], [], []
        for i in firsts:
            n = int(batch["next_n"][i])
            cand_imgs.append(torch.from_numpy(rasterize_params(batch["next_params"][i][:n].numpy(), self.spec)))
            cand_ends.append(batch["next_ends"][i][:n])
            cand_reach.append(batch["next_reach"][i][:n].float())
        sel = torch.tensor(firsts)
        t_idx = batch["task_index"][sel]
        choice = loss.next_actions(batch["next_state"][sel].float(), task_images[t_idx], reward_fields[t_idx],
                                   cand_imgs, chunk, ends=cand_ends, reach=cand_reach)  # fmt: skip
        self.candidates_evaluated += sum(len(c) for c in cand_imgs)
        for rows, imgs, ends, rch, a in zip(todo.values(), cand_imgs, cand_ends, cand_reach, choice, strict=True):
            slots = index[torch.tensor(rows)]
            self.next_action[slots] = imgs[a]
            self.next_action_ends[slots] = ends[a]
            self.next_action_reach[slots] = rch[a]
            self.cache_version[slots] = version
        self.recomputed += len(firsts)
        return len(firsts)

    def loss_batch(self, batch: TensorDictBase, task_images: torch.Tensor,
                   reward_fields: torch.Tensor | None = None) -> TensorDict:  # fmt: skip
        """The tensordict :class:`bbrl.loss.SuccessorFeatureLoss` reads (images as float)."""
        index = batch["index"]
        return TensorDict(
            {
                "state": batch["state"].float(),
                "action_image": batch["action_image"],
                "action_ends": batch["action_ends"],
                "action_reach": batch["action_reach"].float(),
                "target_image": batch["target_image"].float(),
                "discount": batch["discount"],
                "task": task_images[batch["task_index"]],
                "next_state": batch["next_state"].float(),
                "next_action_image": self.next_action[index],
                "next_action_ends": self.next_action_ends[index],
                "next_action_reach": self.next_action_reach[index],
                "terminal": batch["terminal"],
                **({"weight": batch["weight"]} if "weight" in batch.keys() else {}),
                **({"reward_field": reward_fields[batch["task_index"]]} if reward_fields is not None else {}),
                **({"return_image": batch["return_image"].float()} if "return_image" in batch.keys() else {}),
            },
            batch_size=batch.batch_size,
        )

    def state_dict(self) -> dict:
        """What a checkpoint needs: the stored transitions (only the filled part), the A' cache, the generator."""
        n = len(self)
        return {
            "data": self.buffer.storage[:n].clone() if n else None,
            "writer": self.buffer._writer.state_dict(),  # the cursor, for a buffer that wrapped around
            "next_action": self.next_action[: len(self)].clone(),
            "next_action_ends": self.next_action_ends.clone(),
            "next_action_reach": self.next_action_reach.clone(),
            "cache_version": self.cache_version.clone(),
            "generator": self.generator.get_state(),
            "priority": self.priority[:n].clone(),
            "max_priority": self.max_priority,
            "recomputed": self.recomputed,
            "candidates_evaluated": self.candidates_evaluated,
            "task_images": self.task_images.clone(),
            "reward_fields": self.reward_fields.clone(),
        }

    def load_state_dict(self, state: dict) -> None:
        if len(self):
            raise RuntimeError("TransitionReplay.load_state_dict needs an empty buffer")
        if state["data"] is not None:
            self.buffer.extend(state["data"])  # slots 0..n-1 as they were
            self.buffer._writer.load_state_dict(state["writer"])
        n = len(state["next_action"])
        self.next_action[:n] = state["next_action"]
        self.next_action_ends.copy_(state["next_action_ends"])
        self.next_action_reach.copy_(state["next_action_reach"])
        self.cache_version.copy_(state["cache_version"])
        self.generator.set_state(state["generator"])
        if "priority" in state:
            self.priority[: len(state["priority"])] = state["priority"]
            self.max_priority = float(state["max_priority"])
        # torchrl's load_state_dict gives the buffer a new generator: share ours again, so that
        # buffer sampling and working-set draws stay one random stream, as in an uninterrupted run.
        self.buffer.set_rng(self.generator)
        self.recomputed = int(state["recomputed"])
        self.candidates_evaluated = int(state["candidates_evaluated"])
        if "task_images" in state:
            self._task_images = state["task_images"].clone()
            self._reward_fields = state["reward_fields"].clone()
            self.n_tasks = len(self._task_images)
