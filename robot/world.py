"""The ground-truth world of a simulated cell: where the blocks really are (paper §5.2, failure modes).

:class:`World` holds the truly placed blocks with their marker ids and applies a small,
deterministic physical model after each placement:

1. **Settle** (optional): a released block does not sink or float. It is lifted out of a
   support it penetrates, pushed sideways out of a neighbour it penetrates by more than
   half the contact tolerance, and, if it then touches nothing, dropped onto the block(s)
   or floor below it; a block resting tilted on one end of a support face pivots until it
   lies flush (:meth:`World.settled`).
2. **Stability**: the true assembly is checked by :func:`bbrl.stability.check` with a
   tolerant contact model (``tol``, ``angle_tol_deg``), as the placement noise leaves faces
   slightly apart or tilted.
3. **Collapse**: if it is unstable, blocks are removed — first the new block alone, then
   the highest remaining ones — until the rest stands; the removed blocks fall flat,
   ``fall_shift`` sideways away from the structure, onto the nearest free floor spot (or,
   with none left, onto the rubble). This is not a dynamics simulation: it only makes
   perception see that blocks moved, which is what the collapse detection needs.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from bbrl import geometry as geo
from bbrl import stability
from bbrl.geometry import Array, Block, Pose

log = logging.getLogger(__name__)

#: Smallest horizontal overlap (block units) for a block to count as lying below another.
_MIN_SUPPORT_OVERLAP = 0.1
_SAMPLES = 48
#: Distance (block units) under which a released block counts as touching something.
_TOUCH = 2e-3
#: How close (block units) one end of a tilted face must be to a support face to pivot on it.
_NEAR = 0.01


@dataclass(frozen=True)
class PlacedBlock:
    """A block in the cell and the id of the ArUco marker on its front face."""

    marker_id: int
    block: Block


def _vertical_extent(poly: Array, xs: Array) -> tuple[Array, Array]:
    """Lowest and highest ``z`` of a convex polygon along the vertical lines ``x = xs`` (NaN outside)."""
    p0, p1 = poly, np.roll(poly, -1, 0)
    dx = p1[:, 0] - p0[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (xs[:, None] - p0[None, :, 0]) / dx[None, :]
    hit = (t >= -1e-12) & (t <= 1 + 1e-12) & (np.abs(dx)[None, :] > 1e-12)
    z = p0[None, :, 1] + t * (p1[None, :, 1] - p0[None, :, 1])
    lo = np.where(hit, z, np.inf).min(1)
    hi = np.where(hit, z, -np.inf).max(1)
    lo[~np.isfinite(lo)] = np.nan
    hi[~np.isfinite(hi)] = np.nan
    return lo, hi


def _support_gap(poly: Array, other: Array) -> float | None:
    """Vertical gap from ``other``'s top to ``poly``'s bottom where ``other`` lies below it (negative: overlap).

    ``None`` when ``other`` is nowhere below ``poly`` (a side neighbour, or above it).
    """
    lo_x = max(poly[:, 0].min(), other[:, 0].min())
    hi_x = min(poly[:, 0].max(), other[:, 0].max())
    if hi_x - lo_x < _MIN_SUPPORT_OVERLAP:
        return None
    xs = np.linspace(lo_x + 1e-6, hi_x - 1e-6, _SAMPLES)
    bottom, top_self = _vertical_extent(poly, xs)
    bottom_other, top = _vertical_extent(other, xs)
    below = np.isfinite(bottom) & np.isfinite(top) & (bottom_other + top < bottom + top_self)
    return float(np.min(bottom[below] - top[below])) if below.any() else None


def drop_distance(poly: Array, others: list[Array]) -> float:
    """How far ``poly`` must move down (negative: up) to rest on the floor or the polygons below it."""
    gaps = [float(poly[:, 1].min())] + [g for o in others if (g := _support_gap(poly, o)) is not None]
    return min(gaps)


def _shift(block: Block, dx: float = 0.0, dz: float = 0.0) -> Block:
    p = block.pose
    return Block(block.shape, Pose(p.x + dx, p.z + dz, p.theta))


def _push_out(block: Block, other: Array, tol: float) -> Block:
    """Move ``block`` sideways, away from ``other``, until they overlap by at most ``tol / 2``."""
    side = 1.0 if block.pose.x >= geo.polygon_centroid(other)[0] else -1.0

    def sep(dx: float) -> float:
        return float(geo.separation(_shift(block, side * dx).polygon[None], other[None])[0, 0])

    lo, hi = 0.0, 1.0
    if sep(hi) < -0.5 * tol:
        return block
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sep(mid) < 0.0 else (lo, mid)
    return _shift(block, side * hi)


def _rotate_about(block: Block, pivot: Array, delta_deg: float) -> Block:
    c = np.array([block.pose.x, block.pose.z])
    x, z = pivot + geo.rotation(delta_deg) @ (c - pivot)
    return Block(block.shape, Pose(float(x), float(z), block.pose.theta + delta_deg))


def _alignment(poly: Array, others: list[Array], max_deg: float) -> tuple[float, Array] | None:
    """The turn (degrees) and pivot that lay a face of ``poly`` flush on the support face it rests on.

    A support face points upward, lies within ``max_deg`` of anti-parallel to a face of
    ``poly`` and overlaps it by at least ``_MIN_SUPPORT_OVERLAP``; at one end of the overlap
    the two faces touch (within ``_NEAR``): that is the pivot. Of several, the longest
    overlap wins.
    """
    x0, x1 = geo.X_MIN - 10.0, geo.X_MAX + 10.0
    floor = np.array([[x0, -1.0], [x1, -1.0], [x1, 0.0], [x0, 0.0]])  # counter-clockwise; top face at z = 0
    f = geo.faces(poly[None])
    best: tuple[float, float, Array] | None = None
    for other in [floor, *others]:
        g = geo.faces(other[None])
        for j in np.nonzero(g.normal[0, :, 1] > 0.3)[0]:
            n_g, s_g, t_g, len_g = g.normal[0, j], g.start[0, j], g.tangent[0, j], g.length[0, j]
            for i in range(poly.shape[0]):
                n_f, s_f = f.normal[0, i], f.start[0, i]
                if -float(n_f @ n_g) < np.cos(np.radians(max_deg)):
                    continue
                u = (np.stack([s_f, f.end[0, i]]) - s_g) @ t_g
                lo, hi = max(u.min(), 0.0), min(u.max(), len_g)
                if hi - lo < _MIN_SUPPORT_OVERLAP:
                    continue
                ends = s_g + np.outer([lo, hi], t_g)  # the overlap on the support face
                gaps = (ends - s_f) @ n_f  # their distance outside the tilted face
                if np.abs(gaps).min() > _NEAR or np.abs(gaps).max() > 0.2:
                    continue
                delta = float(np.degrees(np.arctan2(-(n_f[0] * n_g[1] - n_f[1] * n_g[0]), -float(n_f @ n_g))))
                if best is None or hi - lo > best[0]:
                    best = (hi - lo, delta, ends[int(np.argmin(np.abs(gaps)))])
    return None if best is None or abs(best[1]) < 1e-9 else (best[1], best[2])


class World:
    """Truly placed blocks of a simulated cell, with settling and a deterministic collapse model.

    Args:
        tol: contact tolerance (block units) of the stability check.
        angle_tol_deg: largest angle between faces still counted as flush.
        mu: friction coefficient.
        settle: let a released block come to rest on its support (see the module docstring).
        collapse: displace blocks when the true assembly is unstable.
        fall_shift: how far (block units) a falling block moves sideways before it lands.
    """

    def __init__(
        self,
        tol: float = 0.03,
        angle_tol_deg: float = 3.0,
        mu: float = stability.DEFAULT_MU,
        settle: bool = True,
        collapse: bool = True,
        fall_shift: float = 1.5,
    ) -> None:
        self.tol = float(tol)
        self.angle_tol_deg = float(angle_tol_deg)
        self.mu = float(mu)
        self.settle = bool(settle)
        self.collapse = bool(collapse)
        self.fall_shift = float(fall_shift)
        self._placed: list[PlacedBlock] = []
        #: Marker ids that fell in the last :meth:`add` (empty when the structure stood).
        self.fallen: tuple[int, ...] = ()

    @property
    def placed(self) -> tuple[PlacedBlock, ...]:
        return tuple(self._placed)

    def clear(self) -> None:
        self._placed = []
        self.fallen = ()

    def is_stable(self, blocks: list[Block] | None = None) -> bool:
        """Tolerant RBE stability of ``blocks`` (default: the whole world); an invalid assembly is not stable."""
        blocks = [p.block for p in self._placed] if blocks is None else blocks
        if not blocks:
            return True
        try:
            result = stability.check(
                [b.polygon for b in blocks], self.mu, tol=self.tol, angle_tol_deg=self.angle_tol_deg, margin=False
            )
        except stability.InvalidAssemblyError as exc:
            log.warning("true world is not a valid assembly (%s): treating it as unstable", exc)
            return False
        return result.stable

    def settled(self, block: Block) -> Block:
        """Where ``block`` comes to rest when released among the current blocks.

        Out of a support it penetrates it is lifted; out of a side neighbour it penetrates by
        more than ``tol / 2`` it is pushed sideways; if it then touches nothing (within
        ``_TOUCH``) it drops onto its support; resting tilted (within ``2 · angle_tol_deg``) on
        one end of a support face, it pivots about that end until it lies flush. A block
        released in exact contact stays put (friction holds it), so exact commands reproduce
        the commanded structure exactly.
        """
        others = [p.block.polygon for p in self._placed]
        drop = drop_distance(block.polygon, others)
        if drop < -_TOUCH:
            block = _shift(block, dz=-drop)
        for _ in range(3):
            if not others:
                break
            sep = geo.separation(block.polygon[None], np.stack(others))[0]
            worst = int(np.argmin(sep))
            if sep[worst] >= -0.5 * self.tol:
                break
            block = _push_out(block, others[worst], self.tol)
        if self._clearance(block, others) > _TOUCH:
            block = _shift(block, dz=-drop_distance(block.polygon, others))
        turn = _alignment(block.polygon, others, 2.0 * self.angle_tol_deg)
        if turn is not None:  # a tilted block pivots on its support until it lies flush
            block = _rotate_about(block, turn[1], turn[0])
            drop = drop_distance(block.polygon, others)
            if drop < -_TOUCH or self._clearance(block, others) > _TOUCH:
                block = _shift(block, dz=-drop)
        return block

    @staticmethod
    def _clearance(block: Block, others: list[Array]) -> float:
        """Smallest distance from ``block`` to the floor or another block."""
        floor = float(block.polygon[:, 1].min())
        if not others:
            return floor
        return min(floor, float(geo.separation(block.polygon[None], np.stack(others)).min()))

    def add(self, marker_id: int, block: Block) -> PlacedBlock:
        """Release ``block`` (settling it if enabled); collapse the structure if it cannot stand."""
        if any(p.marker_id == marker_id for p in self._placed):
            raise ValueError(f"marker id {marker_id} is already in the world")
        landed = PlacedBlock(marker_id, self.settled(block) if self.settle else block)
        self._placed.append(landed)
        self.fallen = ()
        if self.collapse and not self.is_stable():
            self._collapse()
        return landed

    def _collapse(self) -> None:
        """Remove blocks until the rest stands (new block first, then the highest); drop them to the floor."""
        standing = list(self._placed)
        falling = [standing.pop()]
        while standing and not self.is_stable([p.block for p in standing]):
            top = max(range(len(standing)), key=lambda i: standing[i].block.polygon[:, 1].max())
            falling.append(standing.pop(top))
        centre = float(np.mean([p.block.pose.x for p in standing])) if standing else 0.0
        landed = list(standing)
        for p in falling:
            landed.append(PlacedBlock(p.marker_id, self._fall(p.block, centre, [q.block for q in landed])))
        order = {p.marker_id: i for i, p in enumerate(self._placed)}
        self._placed = sorted(landed, key=lambda p: order[p.marker_id])
        self.fallen = tuple(p.marker_id for p in falling)
        log.info("simulated collapse: blocks %s fell", list(self.fallen))

    def _fall(self, block: Block, centre: float, others: list[Block]) -> Block:
        """The block lying flat ``fall_shift`` away from ``centre``: on the nearest free floor spot, or the rubble."""
        local = geo.SHAPES[block.shape].vertices
        half = float(np.abs(local[:, 0]).max())
        side = 1.0 if block.pose.x >= centre else -1.0
        x0 = float(np.clip(block.pose.x + side * self.fall_shift, geo.X_MIN + half, geo.X_MAX - half))
        on_floor = Block(block.shape, Pose(x0, -float(local[:, 1].min()), 0.0))
        if not others:
            return on_floor
        polys = np.stack([b.polygon for b in others])
        xs = np.arange(geo.X_MIN + half, geo.X_MAX - half + 1e-9, 0.05)
        for x in xs[np.argsort(np.abs(xs - x0), kind="stable")]:
            candidate = _shift(on_floor, dx=float(x) - x0)
            if geo.separation(candidate.polygon[None], polys).min() >= 0.05:
                return candidate
        log.warning("no free floor spot for a falling block; it lands on the rubble at x = %.2f", x0)
        high = _shift(on_floor, dz=geo.Z_MAX)
        return _shift(high, dz=-drop_distance(high.polygon, list(polys)))
