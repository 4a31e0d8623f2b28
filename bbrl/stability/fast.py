"""The public check's common case in one pass: validation, contacts and (RBE) from whole arrays.

:func:`system` takes polygons of one vertex count that need no repair (either orientation,
convex with no vertex to merge, above the floor, not overlapping) and returns the matrices of
:func:`~bbrl.stability.equilibrium_matrices` of the validated polygons, entry for entry: the same
arithmetic on every value, the interfaces in the same order. Each numpy call costs about a
microsecond on these tiny arrays, so everything is laid out coordinate first and flat (one
contiguous row per quantity: every vertex, face or face pair of the assembly), and computed once:

* every face of every polygon as one ``(7, v + 1, n)`` table (vertex, outward normal, unit
  tangent, length; vertex-major, face ``v`` repeating face 0 so that "the next vertex" is the
  next row), with the area centroids, the convexity test and the bounding boxes from the same
  rows (sums and extrema over vertices run over rows; numpy is slow along short axes);
* for all pairs whose bounding boxes come within ``tol``, both ends of every face of ``b``
  measured across and along every face of ``a``, one column per face pair (pair by pair, as the
  general path orders its contacts): the separating-axis overlap test and the flush contacts
  both read them;
* ``A`` written by one scatter of every interface's ``3 x 4`` block on each of its two blocks.

It returns None wherever the general path (:mod:`.check`) has something to say (an error,
vertices to merge, mixed vertex counts, an inset, 8 or more vertices: numpy sums those in
another order), and that path decides. A touching pair that the axes of its first polygon do
not clearly separate goes to the general overlap test.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

from bbrl import geometry as geo
from bbrl.geometry import Array, Interfaces
from bbrl.stability.contact import ContactModel
from bbrl.stability.equilibrium import EquilibriumSystem

#: Turns (cross products of consecutive edges) at most this small are straight: the vertex is redundant.
STRAIGHT = 1e-12
#: Relative margin (of the largest coordinate) by which a pair's separation along the axes of its
#: first polygon must clear ``-tol`` here; closer pairs go to the general test. Far above rounding.
OVERLAP_MARGIN = 1e-12
#: Shortest contact segment (:func:`bbrl.geometry.block_interfaces`'s ``min_length``).
MIN_LENGTH = 1e-6
#: The sign of the tangential part of each column's ray (rays n + mu t, n - mu t at each end point).
_RAY_SIGN = np.array([1.0, -1.0, 1.0, -1.0])[:, None]
_POINTS = np.array([[0, 0, 2, 2], [1, 1, 3, 3]])  # the rows of each column's point: p0, p0, p1, p1 (x; z)
# rows of the face table: vertex (x, z), outward normal (x, z), unit tangent (x, z), length
_X, _Z, _NX, _NZ, _TX, _TZ, _LEN = range(7)


#: Most vertices per polygon here: up to 7, numpy sums a polygon's vertices one after the other in any layout.
MAX_VERTICES = 7


@functools.lru_cache(maxsize=64)
def _layout(n: int, v: int) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64]]:
    """Index tables for ``n`` polygons of ``v`` vertices, built once (never modified).

    The pairs ``i < j`` as an ``(n, n)`` mask; for each face pair ``f v + g`` the flat index in
    the face table (polygon 0) of face ``f`` and of face ``g`` (``(v v,)`` each).
    """
    upper = np.triu(np.ones((n, n), bool), 1)
    face_a = np.repeat(np.arange(v), v) * n
    face_b = np.tile(np.arange(v), v) * n  # its end g + 1 is n further (row v repeats vertex 0)
    for arr in (upper, face_a, face_b):
        arr.setflags(write=False)
    return upper, face_a, face_b


@functools.lru_cache(maxsize=256)
def _entries(m: int, kf: int) -> tuple[NDArray[np.int64], Array, NDArray[np.int64]]:
    """For :func:`_columns` (never modified): the interface of each entry, its sign, its values' offsets in ``A``.

    Entry ``e < m`` is interface ``e`` on its ``b`` (``+``), entry ``e >= m`` interface
    ``e - m + kf`` on its ``a`` (``-``). The offsets ``(3, 4, entries)`` in the flattened ``A``
    (``4 m`` columns) leave out the block's first row, ``3 x 4 m`` per block.
    """
    interface = np.concatenate((np.arange(m), np.arange(kf, m)))
    sign = np.where(np.arange(len(interface)) < m, 1.0, -1.0)
    at = np.arange(3)[:, None, None] * (4 * m) + np.arange(4)[:, None] + 4 * interface
    for arr in (interface, sign, at):
        arr.setflags(write=False)
    return interface, sign, at


def _validated(polygons: list | tuple | np.ndarray) -> tuple[Array, Array, float] | None:
    """Polygons ``(n, v, 2)`` counter-clockwise, their areas, the largest coordinate; None if any needs a word.

    The tests of :func:`bbrl.stability.check._polygon` up to the floor and convexity ones (made
    with the faces).
    """
    try:
        arr = np.asarray(polygons, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 3 or not 3 <= arr.shape[1] <= MAX_VERTICES or arr.shape[2] != 2:
        return None
    scale = float(np.maximum.reduce(np.abs(arr), None))  # NaN or infinity anywhere makes it so
    if not math.isfinite(scale):
        return None
    area = geo.polygon_dot_areas(arr)
    if not np.minimum.reduce(area) > 1e-12:  # some polygon clockwise or of zero area (one test for the common case)
        if (np.abs(area) <= 1e-12).any():
            return None
        arr = np.where((area < 0)[:, None, None], arr[:, ::-1], arr)
        area = geo.polygon_dot_areas(arr)  # the areas of the reoriented polygons, as the general path has them
    return arr, area, scale


def _faces(arr: Array) -> tuple[Array, Array, Array] | None:
    """The face table ``(7, v + 1, n)``, the vertices ``(2, v + 2, n)``, the centroids ``(2, n)``.

    None if some vertex turns by at most :data:`STRAIGHT` (to merge, or reflex). The values of
    :func:`bbrl.geometry.faces` and :func:`bbrl.geometry.polygon_centroids`, computed as they compute them.
    """
    n, v = arr.shape[:2]
    pts = np.empty((2, v + 2, n))  # vertices 0 .. v + 1 (v, v + 1 are 0, 1)
    pts[:, :v] = arr.transpose(2, 1, 0)
    pts[:, v:] = pts[:, :2]
    edge = pts[:, 1:] - pts[:, :-1]  # edges 0 .. v
    turn = edge[:, :v] * edge[::-1, 1:]  # (e_x e'_z, e_z e'_x) of each edge e and the next e'
    if np.logical_or.reduce(turn[0] - turn[1] <= STRAIGHT, None):
        return None
    table = np.empty((7, v + 1, n))
    table[_X : _Z + 1] = pts[:, : v + 1]
    sq = edge * edge
    length = np.sqrt(sq[0] + sq[1], out=table[_LEN])
    np.divide(edge, length, out=table[_TX : _TZ + 1])
    table[_NX] = table[_TZ]
    np.negative(table[_TX], out=table[_NZ])
    here, after = pts[:, :v], pts[:, 1 : v + 1]
    sums = np.empty((3, v, n))
    cross = here * after[::-1]  # (x z', z x')
    cross = np.subtract(cross[0], cross[1], out=sums[0])
    np.multiply(here + after, cross, out=sums[1:])
    sums = np.add.reduce(sums, 1)  # over the vertices, one after the other
    return table, pts, sums[1:] / (6.0 * (0.5 * sums[0]))


def _near_pairs(pts: Array, tol: float, upper: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Pairs ``i < j`` whose bounding boxes come within ``tol`` (:func:`bbrl.geometry.near_pairs`).

    None if a polygon lies below the floor.
    """
    v = pts.shape[1] - 2
    lo, hi = np.minimum.reduce(pts[:, :v], 1), np.maximum.reduce(pts[:, :v], 1)  # (2, n)
    if np.minimum.reduce(lo[1]) < -tol:
        return None
    d = lo[:, None, :] - hi[:, :, None]  # (2, n, n): lo_j - hi_i along x, z
    d = np.maximum(d, d.transpose(0, 2, 1))
    return ((np.maximum(d[0], d[1]) <= tol + geo._BOX_SLACK) & upper).nonzero()


def _floor_faces(table: Array, pts: Array, tol: float, cos_tol: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Faces on the floor (:func:`bbrl.geometry.floor_interfaces`): their polygons and their flat vertex index."""
    v, n = table.shape[1] - 1, table.shape[2]
    z = np.abs(pts[1, : v + 1])
    down = (table[_NZ, :v] <= -cos_tol) & (np.maximum(z[:v], z[1:]) <= tol)
    k, f = down.T.nonzero()  # polygon by polygon, as the general path orders them
    return k, f * n + k


#: Rows of the face pairs' data: a's face (the table's rows), b's face normal, (d0, d1, lo, hi).
_NB, _SEG = 7, 9


def _flush_faces(
    arr: Array, table: Array, i: NDArray[np.int64], j: NDArray[np.int64], layout: tuple[NDArray[np.int64], ...],
    tol: float, cos_tol: float, margin: float,
) -> tuple[NDArray[np.int64], Array] | None:  # fmt: skip
    """Flush contacts between the pairs ``(i, j)`` (:func:`bbrl.geometry.block_interfaces`), after the overlap test.

    Every face pair ``(f, g)`` of every pair is one column (pair by pair, as the general path
    orders its contacts). Returns, for each contact, its pair and ``(13, k)`` rows: the face of
    ``a`` (the table's rows), the normal of the face of ``b``, and ``(d0, d1, lo, hi)``: the
    distances of the ends of ``b``'s face from ``a``'s, and the segment along ``a``'s face. None if
    a pair overlaps (the general path names it).
    """
    v, n_pairs = arr.shape[1], len(i)
    _, face_a, face_b = layout
    flat_table = table.reshape(7, -1)
    rows = np.empty((13, n_pairs * v * v))
    fa = flat_table.take((i[:, None] + face_a).reshape(-1), axis=1, out=rows[:7])  # face f of a
    at_b = (j[:, None] + face_b).reshape(-1)  # face g of b (its end g + 1: n further)
    start = flat_table[: _NZ + 1].take(at_b, axis=1)  # b's vertex g and its face's normal
    np.copyto(rows[_NB:_SEG], start[_NX:])
    ends = np.empty((2, 2, rows.shape[1]))  # (end, coord): from a's face start
    np.subtract(start[: _Z + 1], fa[: _Z + 1], out=ends[0])
    np.subtract(flat_table[: _Z + 1].take(at_b + len(arr), axis=1), fa[: _Z + 1], out=ends[1])
    across = ends * fa[_NX : _NZ + 1]
    dist = np.add(across[:, 0], across[:, 1], out=rows[_SEG : _SEG + 2])  # (end, ...): along a's normal
    # the separating axes of a clear -tol by the margin: apart; the rest by the general path's own test
    doubt = np.maximum.reduce(np.minimum.reduce(dist[0].reshape(n_pairs, v, v), 2), 1) < margin - tol
    if np.logical_or.reduce(doubt):
        doubt = doubt.nonzero()[0]
        if not geo.separation_exceeds(arr, arr, i[doubt], j[doubt], -tol, False).all():
            return None
    along = ends * fa[_TX : _TZ + 1]
    pos = along[:, 0] + along[:, 1]
    dot = start[_NX:] * fa[_NX : _NZ + 1]
    flat = np.abs(dist) <= tol
    lo = np.maximum(np.minimum(pos[0], pos[1]), 0.0, out=rows[_SEG + 2])
    hi = np.minimum(np.maximum(pos[0], pos[1]), fa[_LEN], out=rows[_SEG + 3])
    keep = (dot[0] + dot[1] <= -cos_tol) & flat[0] & flat[1] & (hi - lo > MIN_LENGTH)
    q = keep.nonzero()[0]
    return q // (v * v), rows.take(q, axis=1)


def _segments(rows: Array, out: Array) -> None:
    """Contact segments ``p0``, ``p1`` and normals into ``out`` ``(6, k)`` from :func:`_flush_faces`'s rows.

    ``_flush_segments``'s arithmetic: the segment on the mid-line between the two faces, its normal
    the mean of their outward normals.
    """
    n, s, t = rows[_NX : _NZ + 1], rows[_X : _Z + 1], rows[_TX : _TZ + 1]
    nrm = n - rows[_NB:_SEG]
    sq = nrm * nrm
    np.divide(nrm, np.sqrt(sq[0] + sq[1]), out=out[4:6])
    mid = (0.5 * (0.5 * (rows[_SEG] + rows[_SEG + 1]))) * n
    np.add(s + rows[_SEG + 2] * t, mid, out=out[0:2])
    np.add(s + rows[_SEG + 3] * t, mid, out=out[2:4])


def _columns(rows: Array, touched: NDArray[np.int64], kf: int, centroids: Array, mu: float | Array, n: int) -> Array:
    """``A`` ``(3 n, 4 m)`` from the interface rows ``(6, m)`` (floor first), by ``block_columns``'s arithmetic.

    ``touched`` holds the ``b`` of every interface, then the ``a`` of the ``m - kf`` block–block ones:
    the entries, each the ``3 x 4`` block of an interface on one block (negated for ``a``).
    """
    m = rows.shape[1]
    interface, sign, at = _entries(m, kf)
    per = rows.take(interface, axis=1)  # (6, entries)
    if not isinstance(mu, float):
        mu = mu.take(interface)
    vals = np.empty((3, 4, len(touched)))  # (force x, force z, moment) x column x entry
    signed = (mu * per[5:3:-1])[:, None] * _RAY_SIGN  # (mu n_z, mu n_x) x column sign
    fx = np.subtract(per[4], signed[0], out=vals[0])  # rays n ± mu t, t = (-n_z, n_x)
    fz = np.add(per[5], signed[1], out=vals[1])
    arm = per.take(_POINTS, axis=0) - centroids.take(touched, axis=1)[:, None]  # (2, 4, entries)
    np.subtract(arm[0] * fz, arm[1] * fx, out=vals[2])  # moments about the entry's block's centroid
    vals *= sign  # a's entries negated
    vals += 0.0  # no negative zeros (as adding into zeros)
    A = np.zeros(12 * n * m)
    A[((12 * m) * touched + at).reshape(-1)] = vals.reshape(-1)
    return A.reshape(3 * n, 4 * m)


def system(polygons: object, contact: ContactModel) -> EquilibriumSystem | None:
    """The :class:`EquilibriumSystem` of valid polygons of one vertex count; None where the general path decides."""
    if contact.tol < 1e-9 or contact.inset > 0 or contact.max_penetration != contact.tol:
        return None  # the overlap test needs the separation bound (or its own tolerance); insets: the general path
    if not isinstance(polygons, (list, tuple, np.ndarray)) or len(polygons) == 0:
        return None
    tol = contact.tol
    valid = _validated(polygons)
    if valid is None:
        return None
    arr, areas, scale = valid
    n, v = arr.shape[:2]
    layout = _layout(n, v)
    faced = _faces(arr)
    if faced is None:
        return None
    table, pts, centroids = faced
    near = _near_pairs(pts, tol, layout[0])
    if near is None:
        return None
    i, j = near
    cos_tol = math.cos(math.radians(contact.angle_tol_deg))
    on_floor, at = _floor_faces(table, pts, tol, cos_tol)
    kf = len(on_floor)
    found = _flush_faces(arr, table, i, j, layout, tol, cos_tol, OVERLAP_MARGIN * (1.0 + scale)) if len(i) else None
    if found is None and len(i):
        return None
    pair = found[0] if found is not None else np.zeros(0, np.int64)
    m = kf + len(pair)
    touched = np.empty(m + len(pair), np.int64)  # b of every interface, then a of the block–block ones
    touched[:kf] = on_floor
    j.take(pair, out=touched[kf:m])
    i.take(pair, out=touched[m:])
    rows = np.zeros((6, m))  # p0 (x, z), p1 (x, z), normal (x, z) of each interface, the floor's first
    x = pts[0].reshape(-1)
    x.take(at, out=rows[0, :kf])
    x.take(at + n, out=rows[2, :kf])
    rows[5, :kf] = 1.0
    if found is not None:
        _segments(found[1], rows[:, kf:])
    normal = rows[4:6].T
    if m:
        mu = contact.mu if contact.side_mu == contact.mu else contact.friction(normal)
        A = _columns(rows, touched, kf, centroids, mu, n)
    else:
        A = np.zeros((3 * n, 0))
    loads = np.zeros((2, n, 3))  # w: the weights in the vertical-force rows; h: in the horizontal ones
    loads[0, :, 1] = loads[1, :, 0] = contact.density * areas
    a = np.empty(m, np.int64)
    a[:kf] = -1
    a[kf:] = touched[m:]
    ifaces = Interfaces(a, touched[:m], rows[0:2].T, rows[2:4].T, normal)
    unsupported = not np.logical_and.reduce(np.bincount(touched, minlength=n) > 0)
    return EquilibriumSystem(A, loads[0].reshape(-1), loads[1].reshape(-1), ifaces, unsupported=unsupported)
