"""``SuccessorFeatureLoss``: the regression of Algorithm 1 (paper §4.2), in TorchRL's ``LossModule`` pattern.

For a transition ``(S, A, S', T)`` (φ, Ψ and w with the two channels of :mod:`bbrl.features`)::

    A'  = argmax_{A' ∈ A(S')} ⟨Ψθ̄(S', A', T), w(T)⟩          (target network θ̄, feasible A' only)
    Y   = φ(S, A) + γ Ψ_eval(S', A', T)  if S' is not terminal
    Y   = φ(S, A)                        otherwise
    (n-step: Y = Σ_{k<m} γ^k φ(S_{t+k}, A_{t+k}) + γ^m Ψ_eval(S_{t+m}, A', T), batch keys ``target_image``,
     ``discount``; the window stops at the first exploratory action, see :func:`bbrl.replay.compact`)
    L(θ) = mean over the batch, the channels and the image of (Y - Ψθ(S, A, T))²
         (each sample weighted by the batch key ``weight`` when given: prioritised replay's importance weights)
         (+ q_weight · mean over the batch of ⟨Y - Ψθ(S, A, T), w(T)⟩², ``loss_q``, optional)

With ``return_bound`` (not in the paper) each transition also carries ``return_image`` ``G``, the
successor features its own episode achieved from ``(S, A)`` to the end
(:func:`bbrl.replay.compact`): in a deterministic world ``Q*(S, A) ≥ ⟨G, w⟩``, so where
``⟨Y, w⟩ < ⟨G, w⟩`` the target is ``G`` (the lower bound of optimality tightening and
self-imitation learning, in successor-feature form). A solution found once by exploration, or
a relabelled episode (:mod:`bbrl.hindsight`), then holds its value along the whole chain at
once instead of waiting for it to be bootstrapped back one target period at a time. ``raised``
is the fraction of the batch whose target was raised.

``Ψ_eval`` is the online network (``target_eval="online"``: Algorithm 1 as printed, the
default) or the target network (``"target"``: the usual DQN choice). ``S'`` is terminal
when the episode ended there (all targets reached, no feasible placement, a collapse, or
the block budget — the horizon is finite, so there is no future beyond ``max_blocks``).

The argmax over ``A(S')`` needs every candidate of ``S'`` through the target network, and
the target only changes when :class:`torchrl.objectives.HardUpdate` copies the online
weights; so :meth:`next_actions` is called once per stored next state per target period
(the trainer caches its result, ``next_action_image``), not once per sampled batch.

Batch keys (``_AcceptedKeys``): ``state`` ψ(S), ``action_image`` φ(A), ``task`` ξ(T),
``next_state`` ψ(S'), ``next_action_image`` φ(A'), ``terminal``, and (optional)
``action_ends``/``next_action_ends``: whether A (A') surely ends the episode, which zeroes
the network's future part (:class:`bbrl.nets.SuccessorFeatures`), ``action_reach``/
``next_action_reach``: how many targets A (A') newly reaches (φ's reach channel);
``reward_field`` w(T) when ``q_weight > 0`` or ``return_bound`` (given, the output also holds ``q_error``, each
sample's ``|⟨Ψθ − Y, w⟩|``), ``return_image`` with ``return_bound``, ``weight`` per-sample loss weights
(optional), ``next_successor`` Ψ_eval(S', A') computed beforehand (optional; only with
``target_eval="target"``, where it stays fixed for a target period: the trainer computes it once per
working set instead of once per Adam step).

``loss_reach`` (``reach_count_weight > 0``, not in the paper, off by default): ``reach_count_weight ·
mean ((Σ_pixels (Ψ_reach − Y_reach)) / reach_unit)²``, the error of the discounted number of targets
reached, in targets — the only thing of the reach channel that Q uses, since w's reach channel is
constant; the image loss weighs a whole missing target at only a few thousandths.

``loss_q`` is not in the paper (off by default). Only ``Q = ⟨Ψ, w⟩`` decides, and the image loss spreads the
same weight over 4096 pixels whose errors add up in Q: fitting Monte Carlo successor
features of 794 benchmark states (8-16-32 U-Net, 1000 Adam steps) left a held-out mean
|Q error| of 0.53 with the image loss alone and 0.43 with ``q_weight = 0.01``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from torchrl.objectives import LossModule

from bbrl.nets import SuccessorFeatures
from bbrl.policy import q_values


class _NetModule(TensorDictModule):
    """Ψθ as a TensorDictModule (``state, action_image, task -> successor``), for convert_to_functional."""

    def __init__(self, net: SuccessorFeatures) -> None:
        super().__init__(net, in_keys=["state", "action_image", "task"], out_keys=["successor"])


class SuccessorFeatureLoss(LossModule):
    """Successor-feature regression with a target network; returns ``loss_sf`` (plus diagnostics)."""

    @dataclass
    class _AcceptedKeys:
        """Batch keys the loss reads (remap with ``set_keys``)."""

        state: str = "state"
        action_image: str = "action_image"
        action_ends: str = "action_ends"
        action_reach: str = "action_reach"
        task: str = "task"
        next_state: str = "next_state"
        next_action_image: str = "next_action_image"
        next_action_ends: str = "next_action_ends"
        next_action_reach: str = "next_action_reach"
        terminal: str = "terminal"
        reward_field: str = "reward_field"
        target_image: str = "target_image"
        discount: str = "discount"
        return_image: str = "return_image"
        weight: str = "weight"
        next_successor: str = "next_successor"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    value_network: TensorDictModule
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        net: SuccessorFeatures,
        gamma: float = 0.9,
        target_eval: str = "online",
        q_weight: float = 0.0,
        return_bound: bool = False,
        reach_count_weight: float = 0.0,
        reach_unit: float = 1.0,
    ) -> None:
        super().__init__()
        self.q_weight = float(q_weight)
        self.reach_count_weight = float(reach_count_weight)
        self.reach_unit = float(reach_unit)  # pixel mass of one target in the reach channel (a block area)
        self.return_bound = bool(return_bound)
        if target_eval not in ("online", "target"):
            raise ValueError(f"target_eval must be 'online' or 'target', got {target_eval!r}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.gamma = float(gamma)
        self.target_eval = target_eval
        self.convert_to_functional(_NetModule(net), "value_network", create_target_params=True)

    def _keys(self) -> _AcceptedKeys:
        return self.tensor_keys

    def _successor(self, params, state, action, task, ends=None, reach=None) -> torch.Tensor:
        with params.to_module(self.value_network):
            return self.value_network.module(state, action, task, ends, reach)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self._keys()
        state, action, task = tensordict.get(k.state), tensordict.get(k.action_image), tensordict.get(k.task)
        reach = tensordict.get(k.action_reach, None)
        psi = self._successor(self.value_network_params, state, action, task, tensordict.get(k.action_ends, None),
                              reach)  # fmt: skip
        with torch.no_grad():
            psi_next = tensordict.get(k.next_successor, None)
            if psi_next is None:
                psi_next = self.next_successor(tensordict)
            elif self.target_eval != "target":
                raise ValueError("a precomputed next_successor is only valid with target_eval='target' (the online "
                                 "network changes with every step)")  # fmt: skip
            live = (~tensordict.get(k.terminal).reshape(-1).bool()).float()[:, None, None, None]
            # n-step targets (replay's target_image, discount); one-step: φ(S, A) and γ.
            head = tensordict.get(k.target_image, None)
            if head is None:
                head = self.value_network.module.phi(action, reach, task)
            head = head.float()
            discount = tensordict.get(k.discount, None)
            discount = self.gamma if discount is None else discount.reshape(-1, 1, 1, 1)
            target = head + discount * live * psi_next
            out = {}
            if self.return_bound:
                # The episode's own successor features from (S, A) to its end were achieved, so
                # Q*(S, A) >= <G, w>: where the bootstrapped target is worth less, regress onto G.
                returns = tensordict.get(k.return_image).float()
                field = tensordict.get(k.reward_field)
                raised = (returns * field).flatten(1).sum(1) > (target * field).flatten(1).sum(1)
                target = torch.where(raised[:, None, None, None], returns, target)
                out["raised"] = raised.float().mean()
        per_sample = (psi.float() - target).pow(2).flatten(1).mean(1)
        weight = tensordict.get(k.weight, None)
        loss = per_sample.mean() if weight is None else (weight.reshape(-1).to(per_sample.dtype) * per_sample).mean()
        field = tensordict.get(k.reward_field, None)
        if field is not None:
            # the error in Q units, per sample (prioritised replay's priority)
            out["q_error"] = ((psi.detach() - target) * field).flatten(1).sum(1).abs()
        if self.reach_count_weight > 0:
            # The reach channel counts only through its sum (w's reach channel is a constant): penalise the
            # error of the discounted number of targets reached, in targets.
            count = (psi[:, 1] - target[:, 1]).flatten(1).sum(1) / self.reach_unit
            out["loss_reach"] = self.reach_count_weight * count.pow(2).mean()
        if self.q_weight > 0:
            # The decision only needs Q = <Ψ, ρ>: also penalise the error of that projection.
            out["loss_q"] = self.q_weight * ((psi - target) * field).flatten(1).sum(1).pow(2).mean()
        return TensorDict(
            {
                "loss_sf": loss,
                **out,
                "td_error": (psi.detach() - target).pow(2).mean(),
                # pixel mass of each channel of Ψ: future occupancy, and future reach (a block area per target)
                "psi_mass": psi.detach()[:, 0].flatten(1).sum(1).mean(),
                "reach_mass": psi.detach()[:, 1].flatten(1).sum(1).mean(),
            },
            batch_size=[],
        )

    @torch.no_grad()
    def next_successor(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``Ψ_eval(S', A', T)`` of a batch (before the terminal mask); fixed for a target period with ``target``."""
        k = self._keys()
        params = self.value_network_params if self.target_eval == "online" else self.target_value_network_params
        return self._successor(params.detach(), tensordict.get(k.next_state), tensordict.get(k.next_action_image),
                               tensordict.get(k.task), tensordict.get(k.next_action_ends, None),
                               tensordict.get(k.next_action_reach, None))  # fmt: skip

    @torch.no_grad()
    def next_actions(
        self,
        next_states: torch.Tensor,
        tasks: torch.Tensor,
        reward_fields: torch.Tensor,
        candidates: list[torch.Tensor],
        chunk: int = 256,
        ends: list[torch.Tensor] | None = None,
        reach: list[torch.Tensor] | None = None,
    ) -> list[int]:
        """``A' = argmax`` of the *target* network's Q over the feasible candidates of each ``S'``.

        ``next_states`` ``(n, d, d)``, ``tasks`` ``(n, 2, d, d)``, ``reward_fields`` ``(n, 2, d, d)``;
        ``candidates[i]`` ``(k_i, d, d)`` holds only the feasible candidates of state ``i``
        (``k_i >= 1``). All candidates go through the network together, ``chunk`` at a time.
        Returns one index into ``candidates[i]`` per state.
        """
        sizes = [int(c.shape[0]) for c in candidates]
        if not sizes:
            return []
        if min(sizes) == 0:
            raise ValueError("next_actions needs at least one feasible candidate per state (a terminal S' has none)")
        owner = torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes))
        acts = torch.cat(candidates)
        all_ends = torch.cat(ends) if ends is not None else None
        all_reach = torch.cat(reach) if reach is not None else None
        q = torch.empty(len(acts))
        with self.target_value_network_params.to_module(self.value_network):
            net = self.value_network.module
            for lo in range(0, len(acts), chunk):
                o = owner[lo : lo + chunk]
                e = all_ends[lo : lo + chunk] if all_ends is not None else None
                r = all_reach[lo : lo + chunk] if all_reach is not None else None
                psi = net(next_states[o], acts[lo : lo + chunk], tasks[o], e, r)
                q[lo : lo + chunk] = q_values(psi, reward_fields[o]).float().cpu()
        return [int(torch.argmax(part)) for part in torch.split(q, sizes)]
