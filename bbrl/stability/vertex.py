"""The margin LP by simplex pivots from the NNLS solution, with an optimality certificate.

``lambda_right = max { lambda : A alpha + lambda h = w, alpha >= 0 }`` (and ``lambda_left`` with
``-h``) are tiny LPs (``3 n`` rows, ``4 m`` columns) whose start is already known: the NNLS
solution ``alpha_0`` of the stability test is a vertex at ``lambda = 0`` (Lawson–Hanson keeps its
positive columns linearly independent). Completed to a basis, it starts a primal simplex that
maximises ``lambda`` with a few pivots of one dense tableau shared by both directions.

The pivots only *find* a basis ``B``. The answer is then recomputed from ``B`` and certified:

* primal: ``B z = w`` solved afresh gives ``alpha >= 0`` (to rounding) with ``lambda = z_lambda``,
  a feasible point, so ``lambda`` is a lower bound;
* dual: ``B^T y = e_lambda`` gives ``A^T y >= 0`` (to rounding) and ``±h · y = 1``, so every
  feasible ``lambda' = y · w - y · A alpha <= y · w = lambda``: an upper bound equal to it.

Anything else (a rank-deficient ``A``, too many pivots, a certificate that fails) returns None
and the caller solves the LP with clarabel. Pure numpy; no printing.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.linalg import lapack

from bbrl.geometry import Array

#: Tableau entries at most this large are not pivots (the tableau of a well-posed basis is of order 1;
#: a wrong choice only costs a failed certificate, then clarabel).
PIVOT_TOL = 1e-9
#: Relative slack of the primal and dual certificates (rounding, far below any margin that matters).
CERT_RTOL = 1e-9
#: Pivots allowed per direction, as a multiple of the number of rows, before giving up.
MAX_PIVOTS_PER_ROW = 4


def _start_basis(A: Array, x0: Array) -> NDArray[np.int64] | None:
    """Columns of ``A`` forming a nonsingular basis that contains the support of ``x0``, or None."""
    m = A.shape[0]
    support = np.nonzero(x0 > 0)[0]
    p = len(support)
    if p == m:
        return support
    if p > m:
        return None
    rest = np.nonzero(x0 <= 0)[0]
    if p:  # complete in the orthogonal complement of the support's span
        q = np.linalg.qr(A[:, support], mode="complete")[0][:, p:]
        cand = q.T @ A[:, rest]
    else:
        cand = A[:, rest]
    if cand.shape[1] < m - p:
        return None
    r, piv = sla.qr(cand, mode="r", pivoting=True)
    r = r[0] if isinstance(r, tuple) else r
    diag = np.abs(np.diag(r)[: m - p])
    if len(diag) < m - p or diag.min() <= 1e-9 * max(diag.max(), 1.0):
        return None  # A's rows are dependent: no basis of A's columns
    return np.sort(np.concatenate([support, rest[piv[: m - p]]]))


def _pivot_to_optimum(T: Array, basis: NDArray[np.int64], lam: int, cap: float) -> bool:
    """Primal simplex on tableau ``T`` maximising variable ``lam``; modifies ``T`` and ``basis``.

    ``T`` is ``[B^{-1} [A | d | w | I]; reduced costs]``: ``m`` constraint rows and the objective row.
    Returns True at an optimum or once ``lambda`` passes ``cap``; False when the pivots find no end
    (``lambda`` unbounded, or the pivot budget spent).
    Dantzig's rule, then Bland's (no cycling) after ``m`` pivots. Written for few numpy calls per
    pivot: the tableau is tiny.
    """
    m = T.shape[0] - 1
    nv = T.shape[1] - m - 1  # the variables: alpha and lambda
    rhs, cost = T[:m, nv], T[m, :nv]  # views: updated with T
    for it in range(MAX_PIVOTS_PER_ROW * m):
        j = int(np.argmax(cost) if it < m else np.argmax(cost > PIVOT_TOL))
        if not cost[j] > PIVOT_TOL:
            return True
        u = T[:m, j]
        up = u > PIVOT_TOL
        r = int(np.argmin(np.divide(rhs, u, out=np.full(m, np.inf), where=up)))
        if not up[r]:
            return False  # lambda grows without bound (beyond any cap: friction bounds it)
        row = T[r] / u[r]
        T -= T[:, j : j + 1] * row
        T[r] = row
        basis[r] = j
        if j == lam and rhs[r] > cap:
            return True
    return False


def _certified(A: Array, d: Array, w: Array, basis: NDArray[np.int64], lam: int, T: Array, cap: float) -> float | None:
    """The optimum ``lambda`` of ``max {lambda : A alpha + lambda d = w, alpha >= 0}`` if the final tableau proves it.

    ``T`` is ``B^{-1} [A | d | w | I]`` (and the objective row) after the pivots: its ``w`` column
    holds the basic values ``z`` and its last columns ``B^{-1}``, so ``y = B^{-T} e_lambda`` is a row of
    it. Both are checked against the original data, not the tableau's: ``A alpha + lambda d = w`` with ``alpha >= 0``
    (a lower bound) and ``A^T y >= 0``, ``d · y = 1`` (the upper bound ``y · w``), equal to rounding.
    ``cap`` when the primal certificate alone shows a feasible ``lambda >= cap``.
    """
    m, n = A.shape
    rows = np.nonzero(basis == lam)[0]
    if len(rows) == 0:
        return None
    z = T[:m, n + 1]
    if z.min() < -CERT_RTOL * (float(np.abs(z).max()) or 1.0):
        return None
    alpha = np.zeros(n + 1)
    alpha[basis] = z
    value = float(alpha[lam])
    r = A @ alpha[:n] + value * d - w
    w_norm = math.sqrt(float(w.dot(w)))
    if math.sqrt(float(r.dot(r))) > CERT_RTOL * w_norm:
        return None
    if value >= cap:
        return cap
    y = T[rows[0], n + 2 :]
    g = A.T @ y
    tol = CERT_RTOL * float(np.abs(y).max()) * float(np.abs(A).max()) * m
    upper = float(y.dot(w))
    if g.min() < -tol or abs(float(y.dot(d)) - 1.0) > CERT_RTOL or abs(upper - value) > CERT_RTOL * (1.0 + abs(value)):
        return None
    return value


def vertex_margins(A: Array, h: Array, w: Array, x0: Array, cap: float) -> tuple[float, float] | None:
    """``(lambda_right, lambda_left)`` (each at most ``cap``) from the NNLS solution ``x0 >= 0`` of ``A x0 = w``.

    None when the pivots cannot certify an optimum: the caller solves the LP another way.
    """
    m, n = A.shape
    basis = _start_basis(A, x0)
    if basis is None:
        return None
    lu, piv, info = lapack.dgetrf(A[:, basis])
    if info == 0:
        inv, info = lapack.dgetri(lu, piv)
    if info != 0:
        return None
    T0 = np.zeros((m + 1, n + 2 + m))  # [B_0^{-1} [A | h | w | I]; reduced costs]
    T0[:m, :n] = inv @ A
    T0[:m, n] = inv @ h
    T0[:m, n + 1] = np.maximum(inv @ w, 0.0)
    T0[:m, n + 2 :] = inv
    T0[m, n] = 1.0  # lambda's reduced cost; the alphas' are 0 (every basic cost is 0)
    out = []
    for d in (h, -h):
        T, b = T0.copy(), basis.copy()
        if d is not h:
            T[:m, n] = -T[:m, n]
        if not _pivot_to_optimum(T, b, n, cap):
            return None
        value = _certified(A, d, w, b, n, T, cap)
        if value is None:
            return None
        out.append(min(max(value, 0.0), cap))
    return out[0], out[1]
