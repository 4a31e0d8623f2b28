"""Block shapes, poses, polygons, faces and the predicates between them (paper §3.2).

Units are block units: the side of the unit square is 1. The construction space is
``x ∈ [-5, 5]``, ``z ∈ [0, 10]`` with the floor at ``z = 0``.

Every block is a convex quadrilateral (both shapes have four vertices), so a set of
``n`` placed blocks is one ``(n, 4, 2)`` array of counter-clockwise vertices and every
predicate here works on such arrays at once. Face ``i`` of a polygon is the edge from
vertex ``i`` to vertex ``i + 1``; its outward normal points to the right of that edge.

Local shape frames put the area centroid at the origin, so a pose's ``(x, z)`` is the
block's centroid and ``theta`` (degrees, counter-clockwise) its rotation:

* ``square``: faces 0 bottom, 1 right, 2 top, 3 left (all length 1);
* ``trapezoid`` (a regular hexagon of side 1 cut in half): face 0 the long base (length
  2, bottom at ``theta = 0``), 1 the right leg, 2 the short base (length 1, top), 3 the
  left leg; legs at 60° to the long base, height √3/2.

This module is pure numpy: no torch, no printing.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

X_MIN, X_MAX = -5.0, 5.0
Z_MIN, Z_MAX = 0.0, 10.0
TRAPEZOID_HEIGHT = math.sqrt(3.0) / 2.0

#: Default geometric tolerance (block units) for exact, simulated placements.
EXACT_TOL = 1e-6


def rotation(theta_deg: float | Array) -> Array:
    """Rotation matrices ``R(theta)`` for one angle ``(2, 2)`` or many ``(..., 2, 2)``."""
    t = np.deg2rad(np.asarray(theta_deg, dtype=np.float64))
    c, s = np.cos(t), np.sin(t)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def transform(local: Array, x: float | Array, z: float | Array, theta_deg: float | Array) -> Array:
    """Place local vertices ``(v, 2)`` at pose(s); broadcasts over leading pose dimensions."""
    rot = rotation(theta_deg)
    offset = np.stack(np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(z, np.float64)), -1)
    return np.einsum("...ij,vj->...vi", rot, local) + offset[..., None, :]


def _next(a: Array, axis: int = -1) -> Array:
    """``np.roll(a, -1, axis)`` without its overhead: element ``i + 1`` (cyclically) at position ``i``."""
    if axis == -1:
        return np.concatenate((a[..., 1:], a[..., :1]), -1)
    return np.concatenate((a[..., 1:, :], a[..., :1, :]), -2)


def polygon_area(poly: Array) -> float:
    """Signed area (positive for counter-clockwise vertices)."""
    x, z = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, _next(z)) - np.dot(_next(x), z))


def polygon_dot_areas(polys: Array) -> Array:
    """:func:`polygon_area` of each ``(n, v, 2)`` polygon at once, with its arithmetic (each sum a dot product).

    :func:`polygon_areas` sums in another order and may differ in the last bit.
    """
    x, z = polys[..., 0], polys[..., 1]
    return 0.5 * ((x[:, None, :] @ _next(z)[:, :, None])[:, 0, 0] - (_next(x)[:, None, :] @ z[:, :, None])[:, 0, 0])


def polygon_areas(polys: Array) -> Array:
    """Signed areas of ``(n, v, 2)`` polygons."""
    x, z = polys[..., 0], polys[..., 1]
    return 0.5 * (np.sum(x * _next(z), -1) - np.sum(_next(x) * z, -1))


def polygon_centroid(poly: Array) -> Array:
    """Area centroid of a simple polygon (either orientation)."""
    return polygon_centroids(poly[None])[0]


def polygon_centroids(polys: Array) -> Array:
    """Area centroids of ``(n, v, 2)`` polygons."""
    x, z = polys[..., 0], polys[..., 1]
    xn, zn = _next(x), _next(z)
    cross = x * zn - xn * z
    area = 0.5 * cross.sum(-1)
    out = np.empty(area.shape + (2,))  # np.stack's values, without its overhead
    out[..., 0] = ((x + xn) * cross).sum(-1) / (6.0 * area)
    out[..., 1] = ((z + zn) * cross).sum(-1) / (6.0 * area)
    return out


def _centred(vertices: list[tuple[float, float]]) -> Array:
    poly = np.asarray(vertices, dtype=np.float64)
    return poly - polygon_centroid(poly)


@dataclass(frozen=True)
class Shape:
    """A block shape: counter-clockwise vertices in its local frame, centroid at the origin."""

    name: str
    vertices: Array
    #: Rotations (degrees) that map the shape onto itself, used to canonicalise poses.
    symmetry_deg: float

    @property
    def area(self) -> float:
        return polygon_area(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.vertices)


_H = TRAPEZOID_HEIGHT
SHAPES: dict[str, Shape] = {
    "square": Shape("square", _centred([(-0.5, 0.0), (0.5, 0.0), (0.5, 1.0), (-0.5, 1.0)]), 90.0),
    "trapezoid": Shape("trapezoid", _centred([(-1.0, 0.0), (1.0, 0.0), (0.5, _H), (-0.5, _H)]), 360.0),
}
SHAPE_NAMES: tuple[str, ...] = tuple(SHAPES)


@dataclass(frozen=True)
class Pose:
    """Planar pose of a block: centroid ``(x, z)`` in block units, rotation ``theta`` in degrees."""

    x: float
    z: float
    theta: float = 0.0


@dataclass(frozen=True)
class Block:
    """A placed block: a shape name and a pose."""

    shape: str
    pose: Pose

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"unknown shape {self.shape!r}; known shapes: {', '.join(SHAPE_NAMES)}")

    @property
    def polygon(self) -> Array:
        """Counter-clockwise ``(4, 2)`` vertices in the world frame."""
        return transform(SHAPES[self.shape].vertices, self.pose.x, self.pose.z, self.pose.theta)

    def as_dict(self) -> dict[str, float | str]:
        return {"shape": self.shape, "x": self.pose.x, "z": self.pose.z, "theta": self.pose.theta}


@dataclass(frozen=True)
class Faces:
    """Edges of ``(n, v, 2)`` polygons: start/end points, unit tangents and outward normals."""

    start: Array  # (n, v, 2)
    end: Array  # (n, v, 2)
    tangent: Array  # (n, v, 2)
    normal: Array  # (n, v, 2)
    length: Array  # (n, v)

    @property
    def midpoint(self) -> Array:
        return 0.5 * (self.start + self.end)


def faces(polys: Array) -> Faces:
    """Faces of counter-clockwise polygons ``(n, v, 2)``."""
    start = polys
    end = _next(polys, -2)
    edge = end - start
    length = np.sqrt(_dot(edge, edge))  # np.linalg.norm's own arithmetic, without its overhead
    tangent = edge / length[..., None]
    normal = np.concatenate((tangent[..., 1:], -tangent[..., :1]), -1)  # (t_z, -t_x), without np.stack's overhead
    return Faces(start, end, tangent, normal, length)


def _min_last(x: Array) -> Array:
    """``x.min(-1)`` for a short last axis (numpy reduces short axes slowly)."""
    return functools.reduce(np.minimum, [x[..., i] for i in range(x.shape[-1])])


def _max_last(x: Array) -> Array:
    """``x.max(-1)`` for a short last axis."""
    return functools.reduce(np.maximum, [x[..., i] for i in range(x.shape[-1])])


def _dot(u: Array, v: Array) -> Array:
    """``u · v`` over the last axis of length 2 (broadcasting), as ``einsum`` computes it."""
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def _axis_gap(normal: Array, offset: Array, verts: Array) -> Array:
    """Largest gap of ``verts`` ``(..., w, 2)`` beyond the face lines ``normal · x = offset`` ``(..., f)``."""
    proj = normal[..., :, None, 0] * verts[..., None, :, 0] + normal[..., :, None, 1] * verts[..., None, :, 1]
    return _max_last(_min_last(proj) - offset)


def separation(a: Array, b: Array) -> Array:
    """Signed separation of convex polygons along their face normals (separating-axis test).

    ``a`` is ``(k, v, 2)`` and ``b`` is ``(n, w, 2)``; returns ``(k, n)``. A positive value is a
    gap (the polygons are apart by at least that much), zero is touching, a negative value
    is the penetration depth (the smallest translation that separates them).
    """
    fa, fb = faces(a), faces(b)
    # Axes of a: gap = min over b's vertices of n·v minus n·(a's edge point); then the axes of b.
    gap_a = _axis_gap(fa.normal[:, None], _dot(fa.normal, fa.start)[:, None], b[None])
    gap_b = _axis_gap(fb.normal[None], _dot(fb.normal, fb.start)[None], a[:, None])
    return np.maximum(gap_a, gap_b)


def paired_separation(a: Array, b: Array) -> Array:
    """:func:`separation` of the pairs ``(a[p], b[p])``: ``a`` ``(p, v, 2)``, ``b`` ``(p, w, 2)``, returns ``(p,)``.

    The same arithmetic as :func:`separation`, so each value equals the full table's entry.
    """
    fa, fb = faces(a), faces(b)
    gap_a = _axis_gap(fa.normal, _dot(fa.normal, fa.start), b)
    gap_b = _axis_gap(fb.normal, _dot(fb.normal, fb.start), a)
    return np.maximum(gap_a, gap_b)


def _by_vertex(x: Array) -> Array:
    """``(n, v, 2)`` → ``(2, v, n)``: coordinates first, the polygon index last (contiguous)."""
    return np.ascontiguousarray(x.transpose(2, 1, 0))


def separation_exceeds(
    a: Array,
    b: Array,
    i: NDArray[np.int64],
    j: NDArray[np.int64],
    threshold: float,
    strict: bool,
    faces_a: Faces | None = None,
    faces_b: Faces | None = None,
) -> NDArray[np.bool_]:
    """Whether ``separation(a[i[p]], b[j[p]])`` is ``> threshold`` (``strict``) or ``>= threshold``, pair by pair.

    Decided by the axes of ``a`` first; only the pairs still in doubt are tested on the axes
    of ``b`` (the separation is the larger of the two). The arithmetic is :func:`separation`'s,
    laid out with the pair index last so that numpy runs long loops. ``faces_a``/``faces_b``
    may pass precomputed faces.
    """

    def gaps(f: Faces, verts: Array, p: NDArray[np.int64], q: NDArray[np.int64]) -> Array:
        # np.take, not fancy indexing: it keeps the pair axis contiguous
        normal = np.take(_by_vertex(f.normal), p, 2)  # (2, faces, pairs)
        offset = np.take(np.ascontiguousarray(_dot(f.normal, f.start).T), p, 1)  # (faces, pairs)
        v = np.take(_by_vertex(verts), q, 2)  # (2, vertices, pairs)
        proj = normal[0][:, None] * v[0][None] + normal[1][:, None] * v[1][None]  # (faces, vertices, pairs)
        gap = (proj.min(1) - offset).max(0)
        return gap > threshold if strict else gap >= threshold

    ok = gaps(faces(a) if faces_a is None else faces_a, b, i, j)
    rest = np.nonzero(~ok)[0]
    if len(rest):
        ok[rest] = gaps(faces(b) if faces_b is None else faces_b, a, j[rest], i[rest])
    return ok


def bounding_boxes(polys: Array) -> tuple[Array, Array]:
    """Axis-aligned bounding boxes of ``(n, v, 2)`` polygons: lower and upper corners, ``(n, 2)`` each."""
    verts = [polys[..., i, :] for i in range(polys.shape[-2])]
    return functools.reduce(np.minimum, verts), functools.reduce(np.maximum, verts)


def box_gaps(a: tuple[Array, Array], b: tuple[Array, Array]) -> Array:
    """Gaps between the bounding boxes ``a`` (k) and ``b`` (n) of :func:`bounding_boxes`: ``(k, n)``.

    Positive: the boxes are apart by that much along x or z, a lower bound on the distance
    between the polygons; zero or negative: the boxes touch or overlap.
    """
    (lo_a, hi_a), (lo_b, hi_b) = a, b
    gx = np.maximum(lo_b[None, :, 0] - hi_a[:, None, 0], lo_a[:, None, 0] - hi_b[None, :, 0])
    gz = np.maximum(lo_b[None, :, 1] - hi_a[:, None, 1], lo_a[:, None, 1] - hi_b[None, :, 1])
    return np.maximum(gx, gz)


def separation_bound(polys: Array) -> float:
    """A factor ``c`` with ``separation(a, b) >= c · box gap`` for every polygon ``a`` in ``polys`` and disjoint ``b``.

    The separating-axis value of two disjoint convex polygons is at least their distance times
    ``cos(θ / 2)``, θ the largest exterior angle of either one (the distance direction lies in
    the normal cone of a vertex of their Minkowski difference, whose exterior angles are no
    larger than those of each polygon), and the distance is at least the box gap. ``c`` is
    ``cos(θ / 2)`` over ``polys``, shrunk slightly for rounding: 0.5 for squares and trapezoids.
    """
    if len(polys) == 0:
        return 1.0
    t = faces(polys).tangent
    cos_ext = _dot(t, _next(t, -2)).min()
    return float(np.sqrt(max(0.5 * (1.0 + cos_ext), 0.0))) * (1.0 - 1e-9)


def overlaps(a: Array, b: Array, tol: float = EXACT_TOL) -> Array:
    """Whether the interiors of convex polygons overlap by more than ``tol``; ``(k, n)`` bool."""
    return separation(a, b) < -tol


def touches_or_overlaps(a: Array, b: Array, tol: float = EXACT_TOL) -> Array:
    """Whether convex polygons come within ``tol`` of each other (contact included)."""
    return separation(a, b) <= tol


def inside_space(polys: Array, tol: float = EXACT_TOL, boxes: tuple[Array, Array] | None = None) -> Array:
    """Whether every vertex of each ``(k, v, 2)`` polygon lies in the construction space.

    ``boxes`` may pass :func:`bounding_boxes` ``(polys)`` when already computed.
    """
    lo, hi = bounding_boxes(polys) if boxes is None else boxes
    return (lo[:, 0] >= X_MIN - tol) & (hi[:, 0] <= X_MAX + tol) & (lo[:, 1] >= Z_MIN - tol) & (hi[:, 1] <= Z_MAX + tol)


def contains_points(polys: Array, points: Array, tol: float = EXACT_TOL) -> Array:
    """Whether each point ``(m, 2)`` lies inside or on the boundary of each polygon; ``(k, m)``."""
    f = faces(polys)
    # Signed distance of each point to each edge line (negative inside).
    d = np.einsum("kfd,md->kmf", f.normal, points) - np.einsum("kfd,kfd->kf", f.normal, f.start)[:, None, :]
    return (d <= tol).all(-1)


def point_polygon_distance(points: Array, polys: Array) -> Array:
    """Euclidean distance from each point ``(m, 2)`` to each convex polygon ``(k, v, 2)``: ``(k, m)``."""
    f = faces(polys)
    rel = points[None, :, None, :] - f.start[:, None, :, :]  # (k, m, v, 2)
    u = np.clip(np.einsum("kmvd,kvd->kmv", rel, f.tangent), 0.0, f.length[:, None, :])
    closest = f.start[:, None, :, :] + u[..., None] * f.tangent[:, None, :, :]
    d = np.linalg.norm(points[None, :, None, :] - closest, axis=-1).min(-1)
    inside = contains_points(polys, points)
    return np.where(inside, 0.0, d)


def box_polygon(cx: float, cz: float, size: float) -> Array:
    """Axis-aligned square of side ``size`` centred at ``(cx, cz)``, counter-clockwise."""
    h = 0.5 * size
    return np.array([[cx - h, cz - h], [cx + h, cz - h], [cx + h, cz + h], [cx - h, cz + h]], dtype=np.float64)


def canonical_key(shape: str, polygon: Array, decimals: int = 6) -> tuple:
    """A hashable key equal for identical placed polygons of the same shape (any vertex order)."""
    rounded = np.round(polygon, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    return (shape, tuple(sorted(map(tuple, rounded.tolist()))))


def is_convex_ccw(poly: Array, tol: float = 1e-12) -> bool:
    """Whether a polygon is strictly convex with counter-clockwise vertices."""
    edge = _next(poly, -2) - poly
    nxt = _next(edge, -2)
    cross = edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]
    return bool((cross > tol).all())


@dataclass(frozen=True)
class Interfaces:
    """Contact interfaces: segments where two faces lie flush (or a face lies on the floor).

    ``a[k]`` and ``b[k]`` are the two blocks of interface ``k`` (``a = -1`` is the floor);
    ``normal[k]`` is the unit contact normal pointing from ``a`` into ``b`` (the direction
    of a compressive force on ``b``); ``p0[k]``, ``p1[k]`` are the segment's endpoints.
    """

    a: NDArray[np.int64]
    b: NDArray[np.int64]
    p0: Array
    p1: Array
    normal: Array

    def __len__(self) -> int:
        return len(self.a)

    def inset(self, distance: float) -> Interfaces:
        """Move both endpoints of every segment ``distance`` inward; drop segments not longer than ``2 distance``.

        A conservative contact model: the resultant of each interface must then lie at least
        ``distance`` inside its edges, so that structures on the tipping limit count as unstable.
        """
        if distance <= 0 or len(self) == 0:
            return self
        d = self.p1 - self.p0
        length = np.sqrt(_dot(d, d))
        keep = length > 2 * distance
        u = d[keep] / length[keep, None]
        return Interfaces(self.a[keep], self.b[keep], self.p0[keep] + distance * u, self.p1[keep] - distance * u,
                          self.normal[keep])  # fmt: skip

    @staticmethod
    def empty() -> Interfaces:
        z2 = np.zeros((0, 2))
        return Interfaces(np.zeros(0, np.int64), np.zeros(0, np.int64), z2, z2, z2)

    @staticmethod
    def concat(parts: list[Interfaces]) -> Interfaces:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Interfaces.empty()
        return Interfaces(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("a", "b", "p0", "p1", "normal")))


#: Slack (block units) on box-gap shortcuts, far above the rounding of coordinates of order 10.
_BOX_SLACK = 1e-9


def _flush_segments(
    fa: Faces, fb: Faces, i: NDArray[np.int64], j: NDArray[np.int64], tol: float, cos_tol: float, min_length: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], Array, Array, Array]:
    """Flush, anti-parallel face pairs between the polygon pairs ``(fa[i[p]], fb[j[p]])``.

    Returns indices ``(i, j)`` into the two sets, ordered by pair, then face of ``a``, then
    face of ``b``, and the contact segments with normals pointing from ``a[i]`` into ``b[j]``.
    """
    na, nb = fa.normal[i], fb.normal[j]  # (p, faces, 2)
    # n_a · n_b for every face pair, written out (numpy sums a last axis of 2 slowly)
    anti = na[:, :, None, 0] * nb[:, None, :, 0] + na[:, :, None, 1] * nb[:, None, :, 1] <= -cos_tol
    if not anti.any():
        e = np.zeros(0, np.int64)
        z2 = np.zeros((0, 2))
        return e, e, z2, z2, z2
    q, f, g = np.nonzero(anti)
    i, j = i[q], j[q]
    s, length = fa.start[i, f], fa.length[i, f]
    nt = np.concatenate((na[q, f], fa.tangent[i, f]), 1).reshape(-1, 2, 2)  # a's normal and tangent
    e = np.concatenate((fb.start[j, g], fb.end[j, g]), 1).reshape(-1, 2, 2) - s[:, None]  # b's face ends from s
    # (e_0, e_1) · (n, t), each product written out as _dot writes it: du[:, end, axis]
    du = e[:, :, None, 0] * nt[:, None, :, 0] + e[:, :, None, 1] * nt[:, None, :, 1]
    d0, d1, u0, u1 = du[:, 0, 0], du[:, 1, 0], du[:, 0, 1], du[:, 1, 1]
    lo = np.maximum(np.minimum(u0, u1), 0.0)
    hi = np.minimum(np.maximum(u0, u1), length)
    keep = (np.abs(d0) <= tol) & (np.abs(d1) <= tol) & (hi - lo > min_length)
    i, j, s, nt, lo, hi = i[keep], j[keep], s[keep], nt[keep], lo[keep], hi[keep]
    n, t = nt[:, 0], nt[:, 1]
    # Contact normal: the mean of the two outward normals (exactly n for flush faces).
    nrm = n - fb.normal[j, g[keep]]
    nrm /= np.sqrt(_dot(nrm, nrm))[:, None]
    # Put the segment on the mid-line between the two faces.
    mean_gap = 0.5 * (d0[keep] + d1[keep])
    mid = 0.5 * mean_gap[:, None] * n
    p0 = s + lo[:, None] * t + mid
    p1 = s + hi[:, None] * t + mid
    return i, j, p0, p1, nrm


def floor_interfaces(
    polys: Array, index: Array, tol: float = EXACT_TOL, angle_tol_deg: float = 0.1, f: Faces | None = None
) -> Interfaces:
    """Faces of ``polys`` lying on the floor ``z = 0``; ``index`` gives each polygon's block id.

    ``f`` may pass ``faces(polys)`` when already computed.
    """
    f = faces(polys) if f is None else f
    down = (f.normal[..., 1] <= -math.cos(math.radians(angle_tol_deg))) & (
        np.maximum(np.abs(f.start[..., 1]), np.abs(f.end[..., 1])) <= tol
    )
    k, e = np.nonzero(down)
    p0 = f.start[k, e]  # fancy indexing copies
    p1 = f.end[k, e]
    p0[:, 1] = 0.0
    p1[:, 1] = 0.0
    normal = np.zeros((len(k), 2))
    normal[:, 1] = 1.0
    return Interfaces(np.full(len(k), -1, np.int64), np.asarray(index)[k], p0, p1, normal)


def block_interfaces(
    polys_a: Array,
    index_a: Array,
    polys_b: Array,
    index_b: Array,
    tol: float = EXACT_TOL,
    angle_tol_deg: float = 0.1,
    min_length: float = 1e-6,
    upper_only: bool = False,
    faces_a: Faces | None = None,
    faces_b: Faces | None = None,
    pairs: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> Interfaces:
    """Flush face contacts between blocks of set ``a`` and blocks of set ``b``.

    With ``upper_only`` a pair of identical index sets is reported once (``index_a < index_b``).
    Only pairs whose bounding boxes come within ``tol`` are examined: two flush faces have
    points within ``tol`` of each other. ``faces_a``/``faces_b`` may pass precomputed faces, and
    ``pairs`` the pairs (rows of ``a``, rows of ``b``; in row order) left after both of those
    filters (see :func:`near_pairs`).
    """
    if len(polys_a) == 0 or len(polys_b) == 0:
        return Interfaces.empty()
    ia, ib = np.asarray(index_a), np.asarray(index_b)
    if pairs is None:
        gap = box_gaps(bounding_boxes(polys_a), bounding_boxes(polys_b))
        i, j = near_pairs(gap, tol, ia, ib, upper_only)
    else:
        i, j = pairs
    if len(i) == 0:
        return Interfaces.empty()
    fa = faces(polys_a) if faces_a is None else faces_a
    fb = faces(polys_b) if faces_b is None else faces_b
    i, j, p0, p1, nrm = _flush_segments(fa, fb, i, j, tol, math.cos(math.radians(angle_tol_deg)), min_length)
    return Interfaces(ia[i], ib[j], p0, p1, nrm)


def near_pairs(
    gap: Array, tol: float, index_a: NDArray[np.int64], index_b: NDArray[np.int64], upper_only: bool = False
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The pairs :func:`block_interfaces` examines: ``(rows of a, rows of b)`` in row order.

    Those whose :func:`box_gaps` ``gap`` is within ``tol``, with distinct block ids (with
    ``upper_only``: increasing ones).
    """
    near = gap <= tol + _BOX_SLACK
    near &= index_a[:, None] < index_b[None, :] if upper_only else index_a[:, None] != index_b[None, :]
    return np.nonzero(near)


def group_by_vertex_count(polys: Array | list[Array]) -> list[tuple[Array, NDArray[np.int64]]]:
    """Split polygons into ``(stacked polygons, original indices)`` groups of equal vertex count."""
    if isinstance(polys, np.ndarray):
        return [(polys, np.arange(len(polys)))] if len(polys) else []
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(polys):
        groups.setdefault(len(p), []).append(i)
    return [(np.stack([polys[i] for i in idx]), np.asarray(idx, np.int64)) for idx in groups.values()]


def interfaces(polys: Array | list[Array], tol: float = EXACT_TOL, angle_tol_deg: float = 0.1) -> Interfaces:
    """All contact interfaces of an assembly: block–floor and block–block (each pair once).

    ``polys`` is one ``(n, v, 2)`` array or a list of convex polygons with any vertex counts.
    """
    return grouped_interfaces(group_by_vertex_count(polys), tol, angle_tol_deg)


def grouped_interfaces(
    groups: list[tuple[Array, NDArray[np.int64]]], tol: float = EXACT_TOL, angle_tol_deg: float = 0.1
) -> Interfaces:
    """:func:`interfaces` of polygons already split by :func:`group_by_vertex_count`."""
    fs = [faces(p) for p, _ in groups]
    parts = [floor_interfaces(p, idx, tol, angle_tol_deg, f) for (p, idx), f in zip(groups, fs, strict=True)]
    for gi, (pa, ia) in enumerate(groups):
        for gj in range(gi, len(groups)):
            pb, ib = groups[gj]
            parts.append(block_interfaces(pa, ia, pb, ib, tol, angle_tol_deg, upper_only=gi == gj,
                                          faces_a=fs[gi], faces_b=fs[gj]))  # fmt: skip
    return Interfaces.concat(parts)
