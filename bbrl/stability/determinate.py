"""Statically determinate assemblies: (RBE) certified by two linear solves instead of NNLS.

An interface's four columns of ``A`` (rays ``n ± mu t`` at its end points ``p0``, ``p1``) act on
the blocks only through three numbers: the normal forces at the two ends and the friction force
along the contact line (a friction force has the same moment about any centroid at either end:
both lie on that line; to rounding, or less where a contact's normal is tilted within the angle
tolerance, and then the certificate below may fail). When an assembly has as many interfaces as
blocks (a stack, a cantilever, a tower: ``A`` is ``3 n x 4 n``), these ``3 n`` interface forces
are the unknowns of ``3 n`` equations; if their matrix is nonsingular, the forces
``(N0, N1, T)`` that carry a load are unique. They fit in the friction cones (``N0, N1 >= 0``,
``|T| <= mu (N0 + N1)``) exactly when one ray of each interface can be left out: the end with the
smaller normal force takes all its friction at a cone edge, the other end the rest. So the
solution picks, for every interface, the three columns of ``A`` of a basis; the basis is solved on
``A``'s own columns, and a nonnegative solution whose residual, recomputed on ``A``, is at most
``RTOL ||w||`` is a certificate of stability: NNLS minimises that residual, so it is the verdict
:func:`~bbrl.stability.solver.feasible_point` gives (negative rounding of forces that are 0 is
clipped first; the residual is recomputed after). The certificate is a vertex (a basic
solution), as the NNLS point is, so the margin pivots (:mod:`.vertex`) start from it.

Anything else (more interfaces than blocks, a singular system, a cone not met, a residual too
large) returns None and NNLS decides, as before.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from bbrl.geometry import Array

#: For each ray left out (0 .. 3: ``p0 +``, ``p0 -``, ``p1 +``, ``p1 -``), the three kept.
_KEPT = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
_KEPT.setflags(write=False)
#: For each ray left out, the four rays' values from the interface forces ``z = (N0 / 2, N1 / 2, T / (2 mu))``:
#: the end with the smaller normal force carries it on the ray at the friction's side (``T`` at a cone edge
#: there), the other end the normal force and the rest of ``T`` on both rays.
_RAYS = np.array(
    [
        [[0, 0, 0], [2, 0, 0], [1, 1, 1], [-1, 1, -1]],  # p0 + left out: p0 on its - ray
        [[2, 0, 0], [0, 0, 0], [-1, 1, 1], [1, 1, -1]],  # p0 - left out: p0 on its + ray
        [[1, 1, 1], [1, -1, -1], [0, 0, 0], [0, 2, 0]],  # p1 + left out: p1 on its - ray
        [[1, -1, 1], [1, 1, -1], [0, 2, 0], [0, 0, 0]],  # p1 - left out: p1 on its + ray
    ],
    dtype=np.float64,
)
_RAYS.setflags(write=False)
#: Relative residual up to which the rays written from the interface forces are taken as the basis's
#: solution (rounding; beyond it, friction's moments differ between the ends and the basis is solved).
#: An inexact start would cost the margin pivots their certificate (:mod:`.vertex`).
ROUNDING = 1e-12
#: Fewest blocks for which the two solves beat NNLS (measured on stacks: about equal at 6 blocks,
#: NNLS's cost grows about as the cube of the size, the solves' mostly call overhead).
MIN_BLOCKS = 6


@functools.lru_cache(maxsize=64)
def _first_columns(m: int) -> NDArray[np.int64]:
    """The first column of each of ``m`` interfaces, ``(m, 1)`` (never modified)."""
    out = 4 * np.arange(m)[:, None]
    out.setflags(write=False)
    return out


def interface_forces(A: Array) -> tuple[Array, NDArray[np.int32]] | None:
    """The LU factors of the interface-force matrix ``(3 n, 3 n)`` of ``A`` ``(3 n, 4 n)``; None if singular.

    Its columns, interface by interface: ``2 n`` at ``p0``, ``2 n`` at ``p1`` (the sums of each
    end's two rays) and ``2 mu t`` (the difference of ``p0``'s). None as well for another
    shape of ``A`` and below :data:`MIN_BLOCKS` blocks, where NNLS is cheaper.
    """
    rows, cols = A.shape
    if rows < 3 * MIN_BLOCKS or 4 * rows != 3 * cols:
        return None
    rays = A.T.reshape(cols // 4, 4, rows)  # (interface, ray, row): a view
    forces = np.empty((cols // 4, 3, rows))  # the transpose of the matrix, so that LAPACK reads it in place
    np.add(rays[:, 0], rays[:, 1], out=forces[:, 0])
    np.add(rays[:, 2], rays[:, 3], out=forces[:, 1])
    np.subtract(rays[:, 0], rays[:, 1], out=forces[:, 2])
    lu, piv, info = lapack.dgetrf(forces.reshape(rows, rows).T, overwrite_a=True)
    return None if info != 0 else (lu, piv)


def basic_point(A: Array, forces: tuple[Array, NDArray[np.int32]], w: Array, rtol: float) -> tuple[Array, float] | None:
    """A basic ``alpha >= 0`` with ``||A alpha - w|| <= rtol ||w||`` and that relative residual; None if not found.

    ``forces`` is :func:`interface_forces` of ``A``. The rays' values are first written from the
    interface forces (:data:`_RAYS`: exact where friction has the same moment at both ends); where
    that leaves more than :data:`ROUNDING`, the basis is solved on ``A``'s own columns.
    """
    z, info = lapack.dgetrs(forces[0], forces[1], w)
    if info != 0:
        return None
    z = z.reshape(-1, 3)  # (N0 / 2, N1 / 2, T / (2 mu)) of every interface
    # the end with the smaller normal force takes all its friction at the cone edge on the friction's
    # side, the other end the rest: the ray left out is the smaller end's opposite one
    left_out = 2 * (z[:, 0] >= z[:, 1]) + (z[:, 2] >= 0)
    x = np.add.reduce(_RAYS[left_out] * z[:, None, :], 2).reshape(-1)  # (interface, ray) flattened: A's columns
    # a force that is 0 (a degenerate basis: a block centred on its support needs no friction) may come
    # out as -1e-15; clipped, the recomputed residual still certifies the point
    np.maximum(x, 0.0, out=x)
    res = _residual(A, x, w)
    if res <= ROUNDING:
        return x, res
    kept = (_KEPT[left_out] + _first_columns(len(z))).reshape(-1)
    basis = A.T.take(kept, axis=0).T  # A's kept columns, laid out as LAPACK reads them
    _, _, x_basis, info = lapack.dgesv(basis, w, overwrite_a=True)
    if info != 0:
        return None
    x = np.zeros(A.shape[1])
    x[kept] = np.maximum(x_basis, 0.0)
    res = _residual(A, x, w)
    return (x, res) if res <= rtol else None


def _residual(A: Array, x: Array, w: Array) -> float:
    """``||A x - w|| / ||w||`` (``||w||`` taken as 1 when 0)."""
    r = A @ x - w
    return math.sqrt(float(r.dot(r))) / (math.sqrt(float(w.dot(w))) or 1.0)
