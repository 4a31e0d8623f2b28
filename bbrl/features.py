"""Image features of paper §4.2 — φ(A), ψ(S) = Σ φ(A_i), ξ(T), ρ(T) — and the reward r = ⟨φ(S, A), w(T)⟩.

All images are ``d × d`` (default ``d = 64``) over the construction space, pixel pitch
``10 / d`` block units. Row 0 is the top of the space (``z = 10``), column 0 its left
(``x = -5``); pixel ``(i, j)`` has its centre at ``x = -5 + (j + 1/2) p``,
``z = 10 - (i + 1/2) p``.

* **Rasterisation rule**: a pixel belongs to a polygon when its *centre* lies inside the
  polygon or on its boundary. φ(A) is that binary image; a unit square covers 6–7 pixels
  per side (36–49 pixels) depending on where it sits. On the half-unit placement lattice
  no pixel centre lies on a block edge, so touching blocks never share a pixel there.
  Rasterising is vectorised over candidates: each polygon is tested only on the ``w × w``
  window of pixels around its bounding box (``w = 16`` covers every block at any angle).
* **ξ(T)**: channel 0 the obstacles (same rule), channel 1 the targets — by default the
  smooth target field ``G`` below (peak 1 at each target; the network then sees how far
  every pixel is from a target), or with ``target_channel="marks"`` a ``(2 r + 1)²``-pixel
  square around each target (``r = target_radius_px``).
* **φ(S, A)** has two channels (``CHANNELS``): 0, ``occupancy``, the block image φ(A) above; 1,
  ``reach``, mass ``a`` per target that the block newly reaches (``a`` = pixels per unit block
  area; a block reaches a target that lies in or on it, decided exactly from the polygon, as the
  task's success test does). The env reports that count per candidate (``candidate_reach``);
  :func:`action_features` builds the two channels. Where the mass lies is ``reach_at``:
  ``block`` (the default) spreads it evenly over the block's pixels; ``target`` puts it on the
  block's ``REACH_PIXELS`` pixels nearest a target (highest ``G``: the pixels at the target it
  reaches), so that Ψ's reach channel gathers at the targets, where ξ shows them, whichever
  block will reach them. Q is the same either way (w's reach channel is constant); what the
  network has to predict is not.
* **w(T)** (the env's ``reward_field``, ``(2, d, d)``): channel 0 is ρ(T) = ``(G - C) / a`` with
  ``G = max_t exp(-‖p - t‖² / (2 σ²))`` at every pixel centre ``p`` (each target convolved with a
  unit-peak Gaussian of width ``σ`` block units, combined by the maximum, minus a constant ``C``),
  channel 1 the constant ``B / a`` (``B`` = ``reach_bonus``). Both are in units of block area, so
  the reward r(S, A, T) = ⟨φ(S, A), w(T)⟩ = mean of ``G - C`` over the block's area + ``B`` × the
  targets it newly reaches. Successor features keep both channels: Ψ = E[Σ γ^k φ(S_k, A_k)],
  Q = ⟨Ψ, w⟩.

Why the reach channel. With the field alone (``B = 0``, the paper's ρ with ``C = 1``) every reward
is ≤ 0 and running out of blocks ends the costs just as reaching the targets does: a
return-maximising search (``python -m bbrl.objective``) finds failures that beat the best
solution on several benchmark tasks (a few blocks parked next to the targets, discounted by
γ^k, cost less than the tall structure that reaches them). A reach bonus drawn into the image
does not fix this, since targets sit on block edges and corners and a block that reaches one
collects only part of a narrow Gaussian's mass; the exact count does. ``B`` is chosen with the
objective check so that solving beats the best failure found on every task by a clear margin
(table in the README and ``outputs/reference/objective/``).

Why ``C = 1`` and ``σ = 2``. With ``C = 1`` and ``G <= 1`` no block earns more than 0 from the
field, so the field never pays a policy to keep placing blocks around a target (with
``C = 0.8`` a trained agent solved t10 in 8 blocks instead of 3); every block costs, fewer is
better. ``σ = 2`` leaves a gradient at the foot of the tallest benchmark tower (``G = 0.08`` 4.5
blocks below a target and 0.32 at 3 blocks, against 0.01 and 0.14 with ``σ = 1.5``) while
keeping the fields of targets 5–6 blocks apart distinct.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from bbrl import geometry as geo
from bbrl.tasks import Task

WINDOW = 16
#: ``reach_at="target"``: the reach mass of a block lies on its this many pixels nearest a target.
REACH_PIXELS = 4
#: Where φ's reach channel puts a block's reach mass (see the module docstring).
REACH_AT = ("block", "target")
#: The channels of φ(S, A), Ψ and w(T).
CHANNELS = ("occupancy", "reach")


@dataclass(frozen=True)
class FeatureSpec:
    """Resolution and reward-field parameters of the image features.

    The defaults are the run's: ``conf/features/default.yaml`` holds the same values
    (``tests/test_config.py`` checks that they agree).
    """

    size: int = 64
    sigma: float = 2.0  # Gaussian width of the target field, block units
    cost: float = 1.0  # the constant C subtracted from the target field
    target_radius_px: int = 1
    target_channel: str = "field"  # ξ's target channel: "field" (the smooth G) or "marks" (small squares)
    reach_bonus: float = 8.0  # B: reward per target newly reached (the reach channel's weight)
    reach_at: str = "block"  # where the reach channel's mass lies: "block" (its pixels) or "target" (nearest a target)

    def __post_init__(self) -> None:
        if self.size < 8:
            raise ValueError(f"FeatureSpec.size must be at least 8, got {self.size}")
        if self.sigma <= 0:
            raise ValueError(f"FeatureSpec.sigma must be positive, got {self.sigma}")
        if self.cost < 0:
            raise ValueError(f"FeatureSpec.cost (C) must be nonnegative, got {self.cost}")
        if self.reach_bonus < 0:
            raise ValueError(f"FeatureSpec.reach_bonus (B) must be nonnegative, got {self.reach_bonus}")
        if self.target_channel not in ("field", "marks"):
            raise ValueError(f"FeatureSpec.target_channel must be 'field' or 'marks', got {self.target_channel!r}")
        if self.reach_at not in REACH_AT:
            raise ValueError(f"FeatureSpec.reach_at must be one of {REACH_AT}, got {self.reach_at!r}")
        if self.reach_at == "target" and self.target_channel != "field":
            raise ValueError(
                "FeatureSpec.reach_at='target' finds the targets in the target field G: it needs "
                f"target_channel='field' (got {self.target_channel!r})"
            )

    @property
    def pitch(self) -> float:
        return (geo.X_MAX - geo.X_MIN) / self.size

    @property
    def pixels_per_unit_area(self) -> float:
        return 1.0 / self.pitch**2

    @cached_property
    def centres(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixel-centre coordinates: ``x`` per column and ``z`` per row."""
        k = np.arange(self.size) + 0.5
        return geo.X_MIN + k * self.pitch, geo.Z_MAX - k * self.pitch


def rasterize(polygons: NDArray[np.float64], spec: FeatureSpec = FeatureSpec()) -> NDArray[np.bool_]:
    """Binary images ``(k, d, d)`` of convex counter-clockwise polygons ``(k, v, 2)`` (pixel-centre rule)."""
    k = len(polygons)
    d, p = spec.size, spec.pitch
    out = np.zeros((k, d, d), dtype=bool)
    if k == 0:
        return out
    # Window origin: first column/row whose centre can lie inside the bounding box.
    j0 = np.floor((polygons[..., 0].min(1) - geo.X_MIN) / p - 0.5).astype(np.int64)
    i0 = np.floor((geo.Z_MAX - polygons[..., 1].max(1)) / p - 0.5).astype(np.int64)
    local = np.arange(WINDOW)
    cols = j0[:, None] + local[None, :]  # (k, w)
    rows = i0[:, None] + local[None, :]
    xc = geo.X_MIN + (cols + 0.5) * p
    zc = geo.Z_MAX - (rows + 0.5) * p
    f = geo.faces(polygons)
    # Signed distance of each window pixel centre to each edge line: inside when all <= 0.
    nx, nz = f.normal[..., 0], f.normal[..., 1]  # (k, v)
    off = np.einsum("kvd,kvd->kv", f.normal, f.start)
    dist = (
        nx[:, :, None, None] * xc[:, None, None, :]
        + nz[:, :, None, None] * zc[:, None, :, None]
        - off[:, :, None, None]
    )  # (k, v, rows, cols)
    inside = (dist <= 1e-9).all(1)  # (k, w, w)
    valid = (rows >= 0)[:, :, None] & (rows < d)[:, :, None] & (cols >= 0)[:, None, :] & (cols < d)[:, None, :]
    kk, ii, jj = np.nonzero(inside & valid)
    out[kk, rows[kk, ii], cols[kk, jj]] = True
    return out


def rasterize_params(params: NDArray[np.floating], spec: FeatureSpec = FeatureSpec()) -> NDArray[np.bool_]:
    """Images ``(k, d, d)`` of blocks given as rows ``(shape index, x, z, theta)`` (the env's ``candidate_params``)."""
    params = np.asarray(params, np.float64).reshape(-1, 4)
    polys = np.zeros((len(params), 4, 2))
    for s, name in enumerate(geo.SHAPE_NAMES):
        sel = params[:, 0] == s
        if sel.any():
            p = params[sel]
            polys[sel] = geo.transform(geo.SHAPES[name].vertices, p[:, 1], p[:, 2], p[:, 3])
    return rasterize(polys, spec)


def state_image(polygons: NDArray[np.float64], spec: FeatureSpec = FeatureSpec()) -> NDArray[np.float32]:
    """ψ(S) = Σ φ(A_i): the sum of the placed blocks' images, ``(d, d)`` float32."""
    if len(polygons) == 0:
        return np.zeros((spec.size, spec.size), np.float32)
    return rasterize(polygons, spec).sum(0, dtype=np.float32)


def target_field(task: Task, spec: FeatureSpec = FeatureSpec()) -> NDArray[np.float64]:
    """``G = max_t exp(-‖p - t‖² / (2 σ²))`` at every pixel centre: the nearest target's unit-peak Gaussian.

    The maximum, not the sum, over targets: summed fields of several targets exceed 1 over
    wide regions between them (2 targets 5 blocks apart with ``σ = 3``: 1.4 at the midpoint),
    where every block would then cost nothing and point nowhere.
    """
    xc, zc = spec.centres
    g = np.zeros((spec.size, spec.size))
    for tx, tz in task.targets:
        g = np.maximum(g, np.exp(-((xc[None, :] - tx) ** 2 + (zc[:, None] - tz) ** 2) / (2 * spec.sigma**2)))
    return g


def task_image(task: Task, spec: FeatureSpec = FeatureSpec()) -> NDArray[np.float32]:
    """ξ(T): channel 0 obstacles, channel 1 targets; ``(2, d, d)`` float32.

    The target channel is ``spec.target_channel``: ``"field"`` (default) the smooth target
    field ``G`` (peak 1 at each target), ``"marks"`` a ``(2 r + 1)²``-pixel square per target.
    """
    out = np.zeros((2, spec.size, spec.size), np.float32)
    if task.obstacles:
        out[0] = rasterize(task.obstacle_polygons, spec).any(0)
    if spec.target_channel == "field":
        out[1] = target_field(task, spec)
        return out
    r = spec.target_radius_px
    for tx, tz in task.targets:
        j = int(np.clip((tx - geo.X_MIN) / spec.pitch, 0, spec.size - 1))
        i = int(np.clip((geo.Z_MAX - tz) / spec.pitch, 0, spec.size - 1))
        out[1, max(i - r, 0) : i + r + 1, max(j - r, 0) : j + r + 1] = 1.0
    return out


def reward_field(task: Task, spec: FeatureSpec = FeatureSpec()) -> NDArray[np.float32]:
    """w(T), ``(2, d, d)`` float32: ρ(T) = (G - C) / a (``G`` from :func:`target_field`) and the constant B / a."""
    a = spec.pixels_per_unit_area
    out = np.empty((len(CHANNELS), spec.size, spec.size), np.float32)
    out[0] = (target_field(task, spec) - spec.cost) / a
    out[1] = spec.reach_bonus / a
    return out


def action_features(images, reach, focus=None):
    """φ(S, A) ``(k, 2, d, d)`` float32 from block images ``(k, d, d)`` and targets newly reached ``(k,)``.

    Channel 1 holds ``reach × a`` (``a = (d / 10)²`` pixels per unit block area): spread evenly over
    the block's pixels, or, with ``focus`` (ξ's target field ``G`` of each row, ``(k, d, d)``: the
    ``reach_at="target"`` features), evenly over the block's :data:`REACH_PIXELS` pixels where ``G``
    is highest, those nearest the target it reaches. numpy in, numpy out; torch in, torch out.
    """
    a = _pixels_per_unit_area(images.shape[-1])
    if not isinstance(images, np.ndarray):
        import torch

        img = images.float()
        r = torch.as_tensor(reach, dtype=torch.float32, device=img.device).reshape(img.shape[:-2])
        if focus is None:
            n = img.flatten(-2).sum(-1).clamp(min=1.0)
            return torch.stack([img, img * (r * a / n)[..., None, None]], -3)
        flat = img.flatten(-2)
        score = torch.where(flat > 0, focus.float().flatten(-2).expand_as(flat), float("-inf"))
        idx = score.topk(REACH_PIXELS, -1).indices
        near = torch.zeros_like(flat).scatter_(-1, idx, flat.gather(-1, idx))  # only the block's own pixels
        n = near.sum(-1).clamp(min=1.0)
        return torch.stack([img, (near * (r * a / n)[..., None]).reshape(img.shape)], -3)
    img = np.asarray(images, np.float32)
    r = np.asarray(reach, np.float32).reshape(img.shape[:-2])
    if focus is None:
        n = np.maximum(img.reshape(*img.shape[:-2], -1).sum(-1), 1.0)
        return np.stack([img, img * (r * a / n)[..., None, None]], -3).astype(np.float32)
    flat = img.reshape(*img.shape[:-2], -1)
    score = np.where(flat > 0, np.broadcast_to(np.asarray(focus, np.float32).reshape(flat.shape), flat.shape), -np.inf)
    idx = np.argsort(-score, -1, kind="stable")[..., :REACH_PIXELS]
    near = np.zeros_like(flat)
    np.put_along_axis(near, idx, np.take_along_axis(flat, idx, -1), -1)
    n = np.maximum(near.sum(-1), 1.0)
    return np.stack([img, (near * (r * a / n)[..., None]).reshape(img.shape)], -3).astype(np.float32)


def rewards(images, field, reach=None):
    """r(S, A, T) = ⟨φ(S, A), w(T)⟩ for block images ``(k, d, d)`` and targets newly reached ``(k,)``: ``(k,)``.

    ``field`` is w(T) ``(2, d, d)`` (or ρ alone, ``(d, d)``: no reach term). Equal to
    ``⟨action_features(images, reach), field⟩``, computed without building the reach channel.
    numpy arrays in, numpy out; torch tensors in, torch out (torch is imported only then).
    """
    if not isinstance(images, np.ndarray):
        import torch

        f = torch.as_tensor(field, device=images.device)
        r = (images.to(f.dtype) * (f[0] if f.dim() == 3 else f)).flatten(-2).sum(-1)
        if f.dim() == 3 and reach is not None:
            r = r + torch.as_tensor(reach, dtype=f.dtype, device=f.device) * _bonus(f)
        return r
    field = np.asarray(field, np.float32)
    rho = field[0] if field.ndim == 3 else field
    r = (images.astype(np.float32) * rho).reshape(len(images), -1).sum(-1)
    if field.ndim == 3 and reach is not None:
        r = r + np.asarray(reach, np.float32).reshape(-1) * _bonus(field)
    return r


def _pixels_per_unit_area(d: int) -> float:
    return (d / (geo.X_MAX - geo.X_MIN)) ** 2


def _bonus(field):
    """B from w(T): the reach channel's constant value times pixels per unit area."""
    return field[1].reshape(-1)[0] * _pixels_per_unit_area(field.shape[-1])
