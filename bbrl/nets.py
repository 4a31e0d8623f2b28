"""The successor-feature network Ψθ(S, A, T): an image-to-image U-Net (paper §4.2).

Input channels (``INPUT_CHANNELS``), each ``d × d``:

0. ψ(S)  — the state image (sum of the placed blocks' images);
1. φ(A)  — the candidate action's block image;
2. ξ₀(T) — obstacles;
3. ξ₁(T) — targets.

Output: two ``d × d`` images (``bbrl.features.CHANNELS``: occupancy, reach), linear (no
activation) — the successor features ``Ψ(S, A, T) = φ(S, A) + Σ_t γ^t φ(S_t, A_t)`` of the
two-channel φ of :mod:`bbrl.features`, so ``Q = ⟨Ψ, w(T)⟩``.

Architecture (encoder widths given by the caller, one per level: a run takes ``agent.widths``
from ``conf/agent/sf_dqn.yaml``; the README compares the sizes tried): per level
two 3×3 convolutions with ReLU; 2×2 max-pooling between levels; 2×2 transposed
convolutions back up with skip connections (concatenation); a final 1×1 convolution.
Any number of levels ≥ 2 (``len(widths)``); ``d`` must be divisible by ``2^(levels-1)``.

Inference without autograd on CPU (rollouts, the greedy pass, the target argmax and the loss's
``Ψ(S', A')``) runs the same layers through oneDNN's fused convolution + ReLU
(:func:`fused_unet`) instead of one kernel per layer and one per activation, in bf16 or fp32: the
outputs are the layers' own numbers (in bf16 bit for bit: each convolution is the same oneDNN
kernel, the ReLU applied to its output inside it; in fp32 to float32 rounding). Weights and activations are
channels-last in both precisions (about 1.8× faster than the default layout in fp32 on an AVX-512
core; measured: ``python -m bbrl.bench policy``; README). bf16 pays only where the CPU computes it
natively (AVX512-BF16 or AMX): elsewhere it is emulated and slower than fp32, so a run's
``agent.bf16=auto`` resolves to :func:`native_bf16` (:func:`resolve_bf16`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from bbrl.features import CHANNELS, REACH_AT, action_features

INPUT_CHANNELS = ("state", "action", "obstacles", "targets")


def _double_conv(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """Ψθ: ``(N, 4, d, d) -> (N, out_channels, d, d)``."""

    def __init__(
        self, widths: Sequence[int], in_channels: int = len(INPUT_CHANNELS), out_channels: int = len(CHANNELS)
    ) -> None:
        super().__init__()
        widths = [int(w) for w in widths]
        if len(widths) < 2 or min(widths) <= 0:
            raise ValueError(f"UNet widths must be at least two positive ints, got {widths}")
        self.widths = tuple(widths)
        self.down = nn.ModuleList()
        c = in_channels
        for w in widths:
            self.down.append(_double_conv(c, w))
            c = w
        self.up = nn.ModuleList()
        self.merge = nn.ModuleList()
        for w_skip in reversed(widths[:-1]):
            self.up.append(nn.ConvTranspose2d(c, w_skip, 2, stride=2))
            self.merge.append(_double_conv(2 * w_skip, w_skip))
            c = w_skip
        self.head = nn.Conv2d(c, out_channels, 1)

    def zero_output(self) -> None:
        """Zero the last layer, so that the initial output is exactly 0 (used with a residual Ψ)."""
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    @property
    def factor(self) -> int:
        return 2 ** (len(self.widths) - 1)

    def check_size(self, x: torch.Tensor) -> None:
        """Refuse an input whose image size the poolings cannot halve down to the last level."""
        if x.shape[-1] % self.factor or x.shape[-2] % self.factor:
            raise ValueError(f"image size {tuple(x.shape[-2:])} must be divisible by {self.factor}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.check_size(x)
        skips = []
        for i, block in enumerate(self.down):
            if i:
                x = nn.functional.max_pool2d(x, 2)
            x = block(x)
            skips.append(x)
        for up, merge, skip in zip(self.up, self.merge, reversed(skips[:-1]), strict=True):
            x = merge(torch.cat([up(x), skip], 1))
        return self.head(x)


_P1 = [1, 1]


def _fusable() -> bool:
    """Whether this torch build has oneDNN's fused convolution ops (the x86 CPU wheels do)."""
    ops = torch.ops.mkldnn
    return (torch.backends.mkldnn.is_available() and hasattr(ops, "_convolution_pointwise")
            and hasattr(ops, "_convolution_transpose_pointwise"))  # fmt: skip


FUSABLE = _fusable()


def native_bf16() -> bool:
    """Whether this CPU computes bf16 in hardware (AVX512-BF16 or AMX), where bf16 inference and training pay."""
    cpu = getattr(torch, "cpu", None)
    checks = [getattr(cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    return any(bool(check()) for check in checks if callable(check))


def resolve_bf16(setting: object) -> bool:
    """``agent.bf16``: ``true``/``false`` as given, ``"auto"`` → :func:`native_bf16`; anything else is refused."""
    if isinstance(setting, bool):
        return setting
    word = setting.strip().lower() if isinstance(setting, str) else None
    if word in ("auto", "true", "false"):
        return native_bf16() if word == "auto" else word == "true"
    raise ValueError(f"agent.bf16 must be auto, true or false, got {setting!r}")


def fused_unet(unet: UNet, x: torch.Tensor, dtype: torch.dtype = torch.bfloat16) -> torch.Tensor:
    """``unet(x)`` in ``dtype`` without autograd, each 3×3 convolution fused with its ReLU (oneDNN).

    ``x`` ``(N, 4, d, d)``; returns ``dtype`` ``(N, out_channels, d, d)``: for bf16 the same values as
    ``unet(x)`` under bf16 autocast, for float32 those of ``unet(x)``. Reads the module's current weights
    (also those a ``TensorDictParams.to_module`` swapped in), so it is valid for the online and the target
    network.
    """
    cl = torch.channels_last
    conv = torch.ops.mkldnn._convolution_pointwise
    conv_t = torch.ops.mkldnn._convolution_transpose_pointwise

    def w(m: nn.Module) -> tuple[torch.Tensor, torch.Tensor]:
        return m.weight.detach().to(dtype).contiguous(memory_format=cl), m.bias.detach().to(dtype)

    def double(block: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
        for c in (block[0], block[2]):
            x = conv(x, *w(c), _P1, _P1, _P1, 1, "relu", [None], "")
        return x

    unet.check_size(x)
    x = x.to(dtype).contiguous(memory_format=cl)
    skips = []
    for i, block in enumerate(unet.down):
        if i:
            x = nn.functional.max_pool2d(x, 2)
        x = double(block, x)
        skips.append(x)
    for up, merge, skip in zip(unet.up, unet.merge, reversed(skips[:-1]), strict=True):
        y = conv_t(x, *w(up), [0, 0], [0, 0], [2, 2], [1, 1], 1, "none", [None], "")
        x = double(merge, torch.cat([y, skip], 1))
    return conv(x, *w(unet.head), [0, 0], _P1, _P1, 1, "none", [None], "")


def stack_inputs(state: torch.Tensor, action: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
    """Network input ``(N, 4, d, d)`` from ψ(S) ``(N, d, d)``, φ(A) ``(N, d, d)`` and ξ(T) ``(N, 2, d, d)``."""
    return torch.cat([state.unsqueeze(1).float(), action.unsqueeze(1).float(), task.float()], 1)


class SuccessorFeatures(nn.Module):
    """Ψθ(S, A, T) on feature images, channels-last, with optional bf16 autocast (``auto``: :func:`resolve_bf16`).

    ``forward(state, action, task, ends, reach)`` takes ``(N, d, d)``, ``(N, d, d)``, ``(N, 2, d, d)``
    (and ``(N,)``, ``(N,)``) and returns ``(N, 2, d, d)`` in float32. With ``residual`` (the default
    here and in the run config) the U-Net predicts only the future part: ``Ψθ = φ(S, A) + Uθ(ψ, φ, ξ)``,
    which is exact in its first term by the definition ``Ψ = φ(S, A) + Σ_t γ^t φ(S_t, A_t)`` (φ(S, A)
    built from the block image and ``reach``, the targets it newly reaches: the env's
    ``candidate_reach``); so an untrained network already ranks candidates by their immediate
    reward, and training only has to learn what follows.
    ``ends`` (from the env's ``candidate_ends``) zeroes that future for actions that surely end
    the episode — all targets reached or the block budget used up — which the environment
    knows exactly and a network trained on images learned only poorly (measured: terminal
    transitions kept 10–80 pixels of spurious future mass after 1500 steps on a fixed buffer).
    ``reach_support`` (a level of ξ's target field ``G``, or ``None``) keeps the predicted future of
    the reach channel only on the pixels where ``G ≥ reach_support``: with
    ``reach_support = exp(-R² / (2σ²))`` those within ``R`` block units of a target. A block that
    reaches a target contains it, so for ``R`` at least a block's diameter every pixel of every
    reaching block is inside, and the true Ψ's reach channel is zero outside: the mask removes
    only error. It matters because Q counts the reach channel through its sum over all ``d²``
    pixels at weight ``B``: an error of 0.001 on every pixel, which one Adam step on the last
    layer's bias makes, shifts Q by about 0.8 for ``B = 8`` when nothing confines it.
    """

    def __init__(self, widths: Sequence[int], bf16: bool = False, residual: bool = True,
                 reach_support: float | None = None, reach_at: str = "block") -> None:  # fmt: skip
        super().__init__()
        self.unet = UNet(widths)
        self.bf16 = bool(bf16)
        self.residual = bool(residual)
        if reach_at not in REACH_AT:
            raise ValueError(f"reach_at must be one of {REACH_AT} (the features' reach_at), got {reach_at!r}")
        self.reach_at = str(reach_at)
        if reach_support is not None and not 0.0 < float(reach_support) <= 1.0:
            raise ValueError(f"reach_support must be a level of the target field in (0, 1], got {reach_support}")
        self.reach_support = None if reach_support is None else float(reach_support)
        if self.residual:
            self.unet.zero_output()  # the untrained Ψθ is exactly φ(A): a greedy-on-reward policy
        self.unet.to(memory_format=torch.channels_last)

    def forward(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        task: torch.Tensor,
        ends: torch.Tensor | None = None,
        reach: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Ψθ(S, A, T) ``(N, 2, d, d)``.

        ``ends`` ``(N,)`` bool marks actions that surely end the episode (no future), ``reach``
        ``(N,)`` how many targets each action newly reaches (0 when not given).
        """
        x = stack_inputs(state, action, task)
        if ends is not None and not torch.is_grad_enabled():
            # no autograd: the U-Net runs only on the actions with a future (the others' is exactly 0)
            live = ~ends.reshape(-1).bool()
            out = x.new_zeros((len(x), len(CHANNELS), *x.shape[-2:]))
            if bool(live.any()):
                out[live] = self._future(x[live])
        else:
            out = self._future(x)
            if ends is not None:
                out = out * (~ends.reshape(-1, 1, 1, 1)).float()
        if self.reach_support is not None:
            near = (task[:, 1] >= self.reach_support).float().unsqueeze(1)
            out = torch.cat([out[:, :1], out[:, 1:] * near], 1)
        if not self.residual:
            return out
        return out + self.phi(action, reach, task)

    def _future(self, x: torch.Tensor) -> torch.Tensor:
        """The U-Net output (float32) for stacked inputs ``x`` ``(N, 4, d, d)``; fused without autograd on CPU."""
        if FUSABLE and x.device.type == "cpu" and not torch.is_grad_enabled():
            return fused_unet(self.unet, x, torch.bfloat16 if self.bf16 else torch.float32).float()
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            return self.unet(x).float()

    def phi(self, action: torch.Tensor, reach: torch.Tensor | None, task: torch.Tensor) -> torch.Tensor:
        """φ(S, A) ``(N, 2, d, d)`` of the features this network was built for (``reach_at``; ``task`` is ξ(T))."""
        if reach is None:
            reach = torch.zeros(len(action), device=action.device)
        return action_features(action, reach, task[:, 1] if self.reach_at == "target" else None)
