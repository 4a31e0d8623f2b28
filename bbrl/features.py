"""Image features of paper §4.2: φ(A), ψ(S) = Σ φ(A_i), ξ(T), ρ(T), and the reward r = ⟨φ(A), ρ(T)⟩.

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
* **ξ(T)**: channel 0 the obstacles (same rule), channel 1 the targets, each a
  ``(2 r + 1)²``-pixel square (``r = target_radius_px``, default 1) around the pixel
  containing it, so that the U-Net sees a target after two 2× poolings.
* **ρ(T)** = ``(Σ_t exp(-‖p - t‖² / (2 σ²)) - C) / a`` at every pixel centre ``p``: the
  targets convolved with a unit-peak Gaussian of width ``σ`` (block units), minus a
  constant ``C``, divided by ``a`` = pixels per unit block area (``(d / 10)²`` = 40.96),
  so that r(A, T) is in units of block area: a unit square sitting on a target earns
  about ``1 - C`` and one far from every target costs ``C``.

Why ``σ = 1.5`` and ``C = 0.8`` (defaults). A block's reward is the mean of ``G - C`` over
its area (``G`` the Gaussian field). The episode ends when every target is reached, so if a
block placed *next to* a target earned more than ``(1 - γ)`` times what the block reaching
it earns, the return-maximising policy would keep placing blocks around a target before
reaching it. With ``σ = 1.5`` a unit square just below a target averages ``G = 0.79`` and
one touching it at a corner ``G = 0.77`` (measured, ``tests/test_features.py``), so
``C >= 0.79`` is needed: at ``C = 0.8`` only blocks that cover a target earn more than
zero (up to about +0.3), every other block costs (up to 0.8 per unit area far from the
targets) and fewer blocks is better, while ``G`` still falls smoothly from 1 to 0.1 over
3.2 blocks and so points the way up a tower. A smaller ``σ`` gives no signal at the foot
of a tower (``σ = 1``: ``G = 0.12`` two blocks away); a larger one makes blocks beside a
target score like the one on it (``σ = 2``: 0.89 beside, 0.82 at the corner). ``C = 0``
gives no reason to use few blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from bbrl import geometry as geo
from bbrl.tasks import Task

WINDOW = 16


@dataclass(frozen=True)
class FeatureSpec:
    """Resolution and reward-field parameters of the image features."""

    size: int = 64
    sigma: float = 1.5  # Gaussian width of the target field, block units
    cost: float = 0.8  # the constant C subtracted from the target field
    target_radius_px: int = 1

    def __post_init__(self) -> None:
        if self.size < 8:
            raise ValueError(f"FeatureSpec.size must be at least 8, got {self.size}")
        if self.sigma <= 0:
            raise ValueError(f"FeatureSpec.sigma must be positive, got {self.sigma}")
        if self.cost < 0:
            raise ValueError(f"FeatureSpec.cost (C) must be nonnegative, got {self.cost}")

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


def task_image(task: Task, spec: FeatureSpec = FeatureSpec()) -> NDArray[np.float32]:
    """ξ(T): channel 0 obstacles, channel 1 targets; ``(2, d, d)`` float32."""
    out = np.zeros((2, spec.size, spec.size), np.float32)
    if task.obstacles:
        out[0] = rasterize(task.obstacle_polygons, spec).any(0)
    r = spec.target_radius_px
    for tx, tz in task.targets:
        j = int(np.clip((tx - geo.X_MIN) / spec.pitch, 0, spec.size - 1))
        i = int(np.clip((geo.Z_MAX - tz) / spec.pitch, 0, spec.size - 1))
        out[1, max(i - r, 0) : i + r + 1, max(j - r, 0) : j + r + 1] = 1.0
    return out


def reward_field(task: Task, spec: FeatureSpec = FeatureSpec()) -> NDArray[np.float32]:
    """ρ(T) = (Σ_t Gaussian(p - t; σ) - C) / pixels-per-unit-area, ``(d, d)`` float32."""
    xc, zc = spec.centres
    g = np.zeros((spec.size, spec.size))
    for tx, tz in task.targets:
        g += np.exp(-((xc[None, :] - tx) ** 2 + (zc[:, None] - tz) ** 2) / (2 * spec.sigma**2))
    return ((g - spec.cost) / spec.pixels_per_unit_area).astype(np.float32)


def rewards(images, field):
    """r(A, T) = ⟨φ(A), ρ(T)⟩ for a batch of action images ``(k, d, d)``: ``(k,)``.

    numpy arrays in, numpy out; torch tensors in, torch out (torch is imported only then).
    """
    if not isinstance(images, np.ndarray):
        import torch

        f = torch.as_tensor(field, device=images.device)
        return (images.to(f.dtype) * f).flatten(-2).sum(-1)
    return (images.astype(np.float32) * field).reshape(len(images), -1).sum(-1)
