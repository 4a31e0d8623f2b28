"""The successor-feature policy: ``Q(S, A, T) = ⟨Ψθ(S, A, T), w(T)⟩`` over the feasible candidates (paper §4.2).

Ψ and w have two channels (:mod:`bbrl.features`): occupancy against ρ(T), and reach against
the reach bonus.

:class:`SuccessorFeaturePolicy` is the ``TensorDictModule`` that the training rollouts,
``bbrl.evaluate`` and the robot deploy loop all use unchanged. For each state it evaluates
Ψθ for every feasible candidate in one batched call (chunked by ``chunk``), takes the
greedy argmax over the mask (Algorithm 1, line "A ← argmax ...") and, with probability
``epsilon``, a uniformly random feasible candidate instead.

``epsilon`` defaults to 0 here: the greedy policy that evaluation, deploy and the
solved-task curve use (Algorithm 1 prints greedy rollouts). Training sets it every episode
from ``agent.epsilon_start``, ``agent.epsilon_end`` and ``agent.epsilon_decay_episodes``
(``conf/agent/sf_dqn.yaml``: ε-greedy data collection, see the README for why).

Outputs: ``action`` (the chosen index), ``greedy_action`` (the argmax, also when ε picked
another), ``action_value`` (``(K,)``, ``finfo.min`` at masked slots — log
``chosen_action_value``, never a mean of ``action_value``), ``chosen_action_value``, and
with ``return_successor`` the chosen candidate's Ψ ``successor``, ``(2, d, d)``: occupancy and reach (for recordings).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from bbrl.features import CHANNELS, FeatureSpec
from bbrl.nets import SuccessorFeatures


def successor_features(
    net: SuccessorFeatures,
    state: torch.Tensor,
    task: torch.Tensor,
    actions: torch.Tensor,
    chunk: int = 256,
    ends: torch.Tensor | None = None,
    reach: torch.Tensor | None = None,
) -> torch.Tensor:
    """Ψθ(S, A_k, T) for one state ``(d, d)``, its task ``(2, d, d)`` and candidates ``(k, d, d)``: ``(k, 2, d, d)``.

    ``ends`` ``(k,)`` marks candidates that surely end the episode, ``reach`` ``(k,)`` how many targets
    each newly reaches (see :class:`bbrl.nets.SuccessorFeatures`).
    """
    outs = []
    for lo in range(0, len(actions), chunk):
        a = actions[lo : lo + chunk]
        e = ends[lo : lo + chunk] if ends is not None else None
        r = reach[lo : lo + chunk] if reach is not None else None
        outs.append(net(state.expand(len(a), *state.shape), a, task.expand(len(a), *task.shape), e, r))
    if outs:
        return torch.cat(outs)
    return actions.new_zeros((0, len(CHANNELS), *actions.shape[1:]), dtype=torch.float32)


def q_values(psi: torch.Tensor, reward_field: torch.Tensor) -> torch.Tensor:
    """Q = ⟨Ψ, w⟩ for Ψ ``(..., 2, d, d)`` and w ``(2, d, d)`` (or ``(..., 2, d, d)``)."""
    return (psi * reward_field).flatten(-3).sum(-1)


class SuccessorFeaturePolicy(TensorDictModuleBase):
    """Greedy (optionally ε-greedy) policy on ``Q = ⟨Ψθ, w⟩`` over the feasible candidates."""

    in_keys = ["state", "task", "reward_field", "candidates", "action_mask", "candidate_ends", "candidate_reach"]
    out_keys = ["action", "greedy_action", "action_value", "chosen_action_value"]

    def __init__(
        self,
        net: SuccessorFeatures,
        epsilon: float = 0.0,
        seed: int | None = None,
        return_successor: bool = False,
        chunk: int = 256,
    ) -> None:
        super().__init__()
        self.net = net
        self.epsilon = float(epsilon)
        self.return_successor = return_successor
        self.chunk = int(chunk)
        self.rng = np.random.default_rng(seed)
        self.n_candidates_evaluated = 0
        self.inference_seconds = 0.0

    def _row(self, td: TensorDictBase) -> None:
        mask = td.get("action_mask")
        valid = torch.nonzero(mask).reshape(-1)
        if len(valid) == 0:
            raise ValueError("no feasible placement in this state (action_mask is all False)")
        device = next(self.net.parameters()).device
        t0 = time.perf_counter()
        with torch.no_grad():
            ends, reach = td.get("candidate_ends", None), td.get("candidate_reach", None)
            psi = successor_features(
                self.net, td.get("state").to(device), td.get("task").to(device),
                td.get("candidates")[valid].to(device), self.chunk,
                ends[valid].to(device) if ends is not None else None,
                reach[valid].to(device) if reach is not None else None,
            )  # fmt: skip
            q = q_values(psi, td.get("reward_field").to(device)).cpu()
        self.inference_seconds += time.perf_counter() - t0
        self.n_candidates_evaluated += len(valid)
        best = int(torch.argmax(q))
        greedy = int(valid[best])
        chosen = greedy
        if self.epsilon > 0 and self.rng.random() < self.epsilon:
            chosen = int(valid[int(self.rng.integers(len(valid)))])
        values = torch.full(mask.shape, torch.finfo(torch.float32).min)
        values[valid] = q
        td.set("action", torch.tensor(chosen, dtype=torch.int64))
        td.set("greedy_action", torch.tensor(greedy, dtype=torch.int64))
        td.set("action_value", values)
        td.set("chosen_action_value", values[chosen].reshape(1))
        if self.return_successor:
            td.set("successor", psi[int((valid == chosen).nonzero()[0, 0])].cpu())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims == 0:
            self._row(tensordict)
            return tensordict
        flat = tensordict.reshape(-1)
        rows = [flat[i].clone() for i in range(flat.shape[0])]
        for r in rows:
            self._row(r)
        out = torch.stack(rows).reshape(tensordict.batch_size)
        for key in ["action", "greedy_action", "action_value", "chosen_action_value"] + (
            ["successor"] if self.return_successor else []
        ):
            tensordict.set(key, out.get(key))
        return tensordict


def save_policy(path: str | Path, net: SuccessorFeatures, net_config: dict, features: dict,
                meta: dict | None = None) -> Path:  # fmt: skip
    """A trained policy on its own (no replay buffer, no optimiser): what :func:`load_policy` rebuilds it from.

    ``features`` is the run's ``features`` config (:class:`bbrl.features.FeatureSpec` fields): Q is
    ⟨Ψ, w⟩ with w built from it, so a policy is only meaningful with the same features.
    """
    from bbrl.tracking import atomic_torch_save

    p = Path(path)
    atomic_torch_save(
        {"kind": "bbrl-policy", "net": net.state_dict(), "net_config": dict(net_config), "features": dict(features),
         "meta": dict(meta or {})},
        p,
    )  # fmt: skip
    return p


def load_policy(path: str | Path, device: str = "cpu", epsilon: float = 0.0, feature_spec: FeatureSpec | None = None,
                bf16: bool | None = None) -> SuccessorFeaturePolicy:  # fmt: skip
    """A greedy policy from a policy file (:func:`save_policy`), a training checkpoint, or a run directory.

    With ``feature_spec`` (the env's), a policy trained with other features is refused with the
    fields that differ. ``bf16``: run the network in bf16 (``True``) or fp32 (``False``) whatever it
    was trained in; ``None`` keeps the training run's precision. The weights are fp32 either way, so
    only the arithmetic changes: fp32 on a CPU without native bf16 is ~3× faster per candidate
    (README Performance), and a near-tie between two candidates may then break the other way.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "policy.pt" if (p / "policy.pt").exists() else p / "checkpoints" / "last.pt"
    if not p.exists():
        raise FileNotFoundError(f"no policy or checkpoint at {p}")
    ckpt = torch.load(p, map_location=device, weights_only=False)
    if not isinstance(ckpt, dict) or "net" not in ckpt or "net_config" not in ckpt:
        keys = sorted(ckpt)[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"{p} is not a bbrl policy or training checkpoint (keys: {keys})")
    trained = ckpt.get("features") or (ckpt.get("config") or {}).get("features")
    if feature_spec is not None and trained is not None:
        diff = {k: (v, getattr(feature_spec, k)) for k, v in trained.items()
                if hasattr(feature_spec, k) and getattr(feature_spec, k) != v}  # fmt: skip
        if diff:
            raise ValueError(
                f"{p} was trained with other features than this run's: "
                + ", ".join(f"features.{k}={a!r} (here {b!r})" for k, (a, b) in diff.items())
            )
    net_config = dict(ckpt["net_config"])
    if bf16 is not None:
        net_config["bf16"] = bool(bf16)
    net = SuccessorFeatures(**net_config).to(device)
    try:
        net.load_state_dict(ckpt["net"])
    except RuntimeError as exc:
        raise ValueError(
            f"{p}: its weights do not fit the network it describes ({ckpt['net_config']}): {exc}"
        ) from None
    net.eval()
    return SuccessorFeaturePolicy(net, epsilon=epsilon, return_successor=True)
