"""Assembling the equilibrium matrices ``A``, ``w``, ``h`` of (RBE); no solver here."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbrl import geometry as geo
from bbrl.geometry import Array, Interfaces
from bbrl.stability.contact import ContactModel


@dataclass(frozen=True)
class EquilibriumSystem:
    """Equilibrium matrices of an assembly: ``A alpha = w (± lambda h)``, ``alpha >= 0``."""

    A: Array  # (3 n_blocks, 4 n_interfaces)
    w: Array  # (3 n_blocks,) weights in the vertical-force rows
    h: Array  # (3 n_blocks,) weights in the horizontal-force rows
    interfaces: Interfaces
    unsupported: bool = False  # some block has no interface at all


def cross2(u: Array, v: Array) -> Array:
    """z-component of the cross product of 2D vectors (broadcasting)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def contact_rays(ifaces: Interfaces, mu: float | Array) -> tuple[Array, Array]:
    """Friction-cone edge rays and their application points, four per interface: ``(m, 4, 2)`` each.

    ``mu`` is one coefficient or one per interface (:meth:`ContactModel.friction`). Column order
    per interface: (point 0, ray +), (point 0, ray -), (point 1, ray +), (point 1, ray -).
    """
    m = len(ifaces)
    n = ifaces.normal
    t = np.stack([-n[:, 1], n[:, 0]], -1)
    mu_col = np.broadcast_to(np.asarray(mu, np.float64), (m,))[:, None]
    rays = np.stack([n + mu_col * t, n - mu_col * t], 1)  # (m, 2, 2)
    pts = np.stack([ifaces.p0, ifaces.p1], 1)  # (m, 2, 2)
    r = np.broadcast_to(rays[:, None, :, :], (m, 2, 2, 2)).reshape(m, 4, 2)
    p = np.broadcast_to(pts[:, :, None, :], (m, 2, 2, 2)).reshape(m, 4, 2)
    return r, p


def wrench(r: Array, p: Array, centre: Array) -> Array:
    """Force and moment about ``centre`` of unit forces ``r`` at points ``p``: ``(..., 3)``."""
    return np.concatenate([r, cross2(p - centre, r)[..., None]], -1)


#: The sign of the tangential part of each column's ray (rays n + mu t, n - mu t at each end point).
_RAY_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def _ray_components(ifaces: Interfaces, mu: float | Array) -> Array:
    """Effect of each column on block ``b`` of its interface: ``(m, 3, 4)``, the moment row left unset.

    Rays ``n ± mu t`` with ``t = (-n_z, n_x)``: x components ``n_x ∓ mu n_z``, z components ``n_z ± mu n_x``
    (``a - (-b)`` is exactly ``a + b``, so the signs may multiply).
    """
    m = len(ifaces)
    mu = np.asarray(mu, np.float64)
    mu_t = (mu[:, None] if mu.ndim else mu) * ifaces.normal[:, ::-1]  # mu (n_z, n_x)
    mu_t[:, 0] = -mu_t[:, 0]  # mu t = (-mu n_z, mu n_x)
    wb = np.empty((m, 3, 4))  # (force x, force z, moment) x (column)
    wb[:, :2] = ifaces.normal[:, :, None] + mu_t[:, :, None] * _RAY_SIGN
    return wb


def _column_points(ifaces: Interfaces) -> tuple[Array, Array]:
    """The x and z of the point of each column: ``(m, 4)`` each (points 0, 0, 1, 1)."""
    points = np.concatenate((ifaces.p0, ifaces.p0, ifaces.p1, ifaces.p1), 1).reshape(len(ifaces), 4, 2)
    return points[..., 0], points[..., 1]


def block_columns(ifaces: Interfaces, centroids: Array, mu: float | Array) -> Array:
    """All columns of ``A`` for ``n`` blocks in order (block ``k`` in rows ``3k .. 3k + 2``): ``(3 n, 4 m)``.

    :func:`interface_columns` with every block present, written as (block, component,
    interface, column) slices.
    """
    n, m = len(centroids), len(ifaces)
    out = np.zeros((n + 1, 3, m, 4))  # one block more: the floor's (a = -1), dropped at the end
    if m == 0:
        return out[:n].reshape(3 * n, 0)
    wb = _ray_components(ifaces, mu)
    x, z = _column_points(ifaces)
    blocks = np.concatenate((ifaces.b, ifaces.a))  # the two blocks of each interface: b (+ forces), then a (-)
    # a = -1 (the floor) picks the last block's centroid: that moment lands in the dropped block
    c = centroids[blocks].reshape(2, m, 1, 2)
    moment = (x - c[..., 0]) * wb[:, 1] - (z - c[..., 1]) * wb[:, 0]  # (2, m, 4): about b's centroid, a's
    w = np.empty((2, m, 3, 4))
    w[0], w[1] = wb, -wb
    w[0, :, 2], w[1, :, 2] = moment[0], -moment[1]
    # 0.0 +: the same signed zeros as adding into zeros; b and a differ, so no entry is written twice
    out[blocks, :, np.concatenate((np.arange(m), np.arange(m)))] = 0.0 + w.reshape(2 * m, 3, 4)
    return out[:n].reshape(3 * n, 4 * m)


def interface_columns(
    ifaces: Interfaces, centroids: Array, row_of: NDArray[np.int64], n_rows: int, mu: float | Array
) -> Array:
    """Columns of ``A`` for the given interfaces; ``row_of[block]`` is its first row, or -1 if absent.

    The arithmetic of :func:`contact_rays` and :func:`wrench`, written out per coordinate.
    """
    m = len(ifaces)
    if n_rows % 3 == 0 and len(row_of) * 3 == n_rows and (row_of == np.arange(0, n_rows, 3)).all():
        return block_columns(ifaces, centroids, mu)  # every block present, in order
    cols = np.zeros((n_rows, 4 * m))
    if m == 0:
        return cols
    wb = _ray_components(ifaces, mu)
    x, z = _column_points(ifaces)
    fx, fz = wb[:, 0], wb[:, 1]
    col = np.arange(4 * m).reshape(m, 4)
    for side, sign in ((ifaces.b, 1.0), (ifaces.a, -1.0)):
        valid = side >= 0
        rows = np.where(valid, row_of[np.maximum(side, 0)], -1)
        k = np.nonzero(valid & (rows >= 0))[0]
        if len(k) == 0:
            continue
        c = centroids[side[k]]
        moment = (x[k] - c[:, :1]) * fz[k] - (z[k] - c[:, 1:]) * fx[k]
        wr = sign * np.stack([fx[k], fz[k], moment], -1)  # (mk, 4, 3)
        cols[rows[k][:, None, None] + np.arange(3), col[k][..., None]] += wr
    return cols


def equilibrium_matrices(
    polygons: Array | list[Array], contact: ContactModel, ifaces: Interfaces | None = None
) -> EquilibriumSystem:
    """Assemble ``A``, ``w`` and ``h`` for counter-clockwise convex polygons (floor at z = 0).

    ``polygons`` is one ``(n, v, 2)`` array or a list of polygons with any vertex counts.
    Contacts are found with ``contact.tol`` / ``contact.angle_tol_deg`` (unless ``ifaces`` is
    given) and shrunk by ``contact.inset`` at both ends (:meth:`Interfaces.inset`).
    """
    if not isinstance(polygons, np.ndarray):
        polygons = list(polygons)
    groups = geo.group_by_vertex_count(polygons)
    n = len(polygons)
    centroids = np.zeros((n, 2))
    areas = np.zeros(n)
    for polys, idx in groups:  # polygons of one vertex count at once
        centroids[idx] = geo.polygon_centroids(polys)
        areas[idx] = geo.polygon_dot_areas(polys)
    if ifaces is None:
        ifaces = geo.grouped_interfaces(groups, contact.tol, contact.angle_tol_deg) if n else Interfaces.empty()
    return assemble(centroids, areas, ifaces, contact)


def assemble(centroids: Array, areas: Array, ifaces: Interfaces, contact: ContactModel) -> EquilibriumSystem:
    """:func:`equilibrium_matrices` from the blocks' centroids ``(n, 2)``, areas ``(n,)`` and contacts."""
    n = len(areas)
    ifaces = ifaces.inset(contact.inset)
    weights = contact.density * areas
    A = block_columns(ifaces, centroids, contact.friction(ifaces.normal))
    w = np.zeros(3 * n)
    h = np.zeros(3 * n)
    w[1::3] = weights
    h[0::3] = weights
    touched = np.zeros(n + 1, bool)  # one slot more: the floor's -1
    touched[ifaces.b] = True
    touched[ifaces.a] = True
    return EquilibriumSystem(A, w, h, ifaces, unsupported=bool(n and not touched[:n].all()))
