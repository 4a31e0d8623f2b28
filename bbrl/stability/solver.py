"""Deciding (RBE) and solving the margin LP on assembled matrices."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.optimize import nnls as _checked_nnls

try:  # the compiled solver behind scipy.optimize.nnls (the same code and arguments, without the wrapper)
    from scipy.optimize._nnls import _nnls as _compiled_nnls
except ImportError:  # pragma: no cover - another scipy layout: the public function
    _compiled_nnls = None

from bbrl.geometry import Array
from bbrl.stability import determinate
from bbrl.stability.equilibrium import EquilibriumSystem
from bbrl.stability.vertex import vertex_margins

#: Relative equilibrium residual (of ``||w||``) under which an assembly counts as stable.
RTOL = 1e-6
#: Upper bound on the margin LP's lambda (and the margin of the empty assembly).
MARGIN_CAP = 100.0

#: Stability statuses (:attr:`StabilityResult.status`): what a check decided about the assembly.
STABLE, UNSTABLE, SOLVER_FAILURE = "stable", "unstable", "solver_failure"
#: Outcomes of one clarabel LP solve: an optimum found, the LP infeasible, no answer. Distinct from
#: the stability statuses: the margin LP "solved" says that its lambdas are optimal, not what is stable.
LP_SOLVED, LP_INFEASIBLE, LP_FAILED = "lp_solved", "lp_infeasible", "lp_failed"


@dataclass(frozen=True)
class StabilityResult:
    """Outcome of a stability check."""

    stable: bool
    margin: float
    status: str  # "stable" | "unstable" | "solver_failure"
    residual: float = 0.0  # relative equilibrium residual min ||A alpha - w|| / ||w||
    n_interfaces: int = 0
    margin_right: float = 0.0
    margin_left: float = 0.0

    def as_dict(self) -> dict[str, object]:
        return {"stable": self.stable, "margin": self.margin, "status": self.status, "n_interfaces": self.n_interfaces}


#: Relative tolerance on the NNLS optimality (KKT) conditions that certify "unstable".
KKT_RTOL = 1e-9


def nnls(A: Array, w: Array, maxiter: int) -> tuple[Array, float]:
    """``scipy.optimize.nnls(A, w, maxiter=maxiter)`` for finite float64 arrays: ``(x, rnorm)``.

    The public function first converts and scans its inputs for NaN and infinity (``asarray_chkfinite``)
    behind a deprecation wrapper, a few microseconds per call that the feasible set pays ~30 times per
    state; matrices assembled from validated polygons are finite, so the compiled solver is called on
    them directly (the same result, bit for bit). Raises ``RuntimeError`` when the iteration limit is
    reached, as the public function does.
    """
    if _compiled_nnls is None:  # pragma: no cover
        return _checked_nnls(A, w, maxiter=maxiter)
    x, rnorm, info = _compiled_nnls(np.ascontiguousarray(A, np.float64), np.ascontiguousarray(w, np.float64), maxiter)
    if info == 3:
        raise RuntimeError("Maximum number of iterations reached.")
    return x, rnorm


def feasibility(A: Array, w: Array) -> tuple[str, float]:
    """Decide ``exists alpha >= 0: A alpha = w`` by NNLS: ``(status, relative residual)``.

    SciPy's NNLS can return a suboptimal point together with a false ``rnorm = 0``
    (scipy/scipy#25389, still present in 1.17), so neither of its outputs is trusted:
    "stable" needs the certificate ``alpha >= 0`` with a small *recomputed* residual, and
    "unstable" needs ``alpha`` to satisfy the NNLS optimality conditions (gradient
    ``g = A^T (A alpha - w) >= 0``, ``g = 0`` where ``alpha > 0``), which make the residual
    the true minimum. Anything else (no convergence, a failed optimality check) is decided
    by clarabel's LP.
    """
    status, res, _ = feasible_point(A, w)
    return status, res


def feasible_point(A: Array, w: Array) -> tuple[str, float, Array | None]:
    """:func:`feasibility`, with the certificate ``alpha >= 0`` when stable (else ``None``)."""
    if A.shape[1] == 0:
        return UNSTABLE, 1.0, None
    scale = math.sqrt(float(w.dot(w))) or 1.0  # np.linalg.norm, without its overhead
    try:
        x, _ = nnls(A, w, 50 * A.shape[1])
    except RuntimeError:
        return _feasibility_lp(A, w)
    r = A @ x - w
    res = math.sqrt(float(r.dot(r))) / scale
    if not math.isfinite(res):
        return _feasibility_lp(A, w)
    if res <= RTOL and np.logical_and.reduce(x >= 0):  # (the ufunc: no Python-level wrapper)
        return STABLE, res, x
    g = A.T @ r
    tol = KKT_RTOL * scale * (float(np.abs(A).max()) or 1.0) * A.shape[0]
    if (g >= -tol).all() and (np.abs(g[x > 0]) <= tol).all():
        return UNSTABLE, res, None
    return _feasibility_lp(A, w)


def robust_feasibility(A: Array, w: Array, h: Array, min_margin: float) -> tuple[str, float]:
    """Decide ``A alpha = w`` and, when ``min_margin > 0``, also ``A alpha = w ± min_margin h`` (``alpha >= 0``).

    The λ for which ``A alpha = w + λ h`` is feasible form an interval (a projection of a
    convex set); when it holds 0, testing its two ends decides ``margin >= min_margin``
    exactly, with two more NNLS tests instead of the margin LP.
    """
    status, res, _ = _robust_point(A, w, h, min_margin)
    return status, res


def _robust_point(
    A: Array, w: Array, h: Array, min_margin: float, forces: tuple[Array, Array] | None = None
) -> tuple[str, float, Array | None]:
    """:func:`robust_feasibility`, with the certificate ``alpha >= 0`` of ``A alpha = w`` when stable.

    ``forces`` (:func:`.determinate.interface_forces` of a statically determinate assembly's ``A``)
    lets each load be certified by two linear solves first.
    """
    status, res, x = _point(A, w, forces)
    if status != STABLE or min_margin <= 0:
        return status, res, x
    for sign in (1.0, -1.0):
        status, _, _ = _point(A, w + sign * min_margin * h, forces)
        if status != STABLE:
            return status, res, None
    return STABLE, res, x


def _point(A: Array, w: Array, forces: tuple[Array, Array] | None) -> tuple[str, float, Array | None]:
    """:func:`feasible_point`, certified without NNLS where ``forces`` allow (:mod:`.determinate`)."""
    if forces is not None:
        found = determinate.basic_point(A, forces, w, RTOL)
        if found is not None:
            return STABLE, found[1], found[0]
    return feasible_point(A, w)


def _settings() -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.max_iter = 200
    return s


def _lp_outcome(sol: object) -> str:
    """:data:`LP_SOLVED`, :data:`LP_INFEASIBLE` or :data:`LP_FAILED` from a clarabel solution."""
    name = str(getattr(sol, "status", ""))
    if name.endswith("PrimalInfeasible"):  # includes AlmostPrimalInfeasible
        return LP_INFEASIBLE
    if name.endswith("Solved"):  # includes AlmostSolved
        return LP_SOLVED
    return LP_FAILED


#: The stability decided by the feasibility LP's outcome: feasible is stable.
_FEASIBILITY_STATUS = {LP_SOLVED: STABLE, LP_INFEASIBLE: UNSTABLE, LP_FAILED: SOLVER_FAILURE}


def feasibility_lp(A: Array, w: Array) -> tuple[str, float]:
    """Decide (RBE) as an LP with clarabel: ``A alpha + s = w, s = 0``; ``-alpha + s = 0, s >= 0``."""
    status, res, _ = _feasibility_lp(A, w)
    return status, res


def _feasibility_lp(A: Array, w: Array) -> tuple[str, float, Array | None]:
    m, n = A.shape
    Ac = sp.vstack([sp.csc_matrix(A), -sp.identity(n, format="csc")]).tocsc()
    b = np.concatenate([w, np.zeros(n)])
    cones = [clarabel.ZeroConeT(m), clarabel.NonnegativeConeT(n)]
    try:
        sol = clarabel.DefaultSolver(sp.csc_matrix((n, n)), np.zeros(n), Ac, b, cones, _settings()).solve()
    except Exception:  # noqa: BLE001 - any solver crash is a status, not a crash of the run
        return SOLVER_FAILURE, math.inf, None
    status = _FEASIBILITY_STATUS[_lp_outcome(sol)]
    if status != STABLE:
        return status, math.inf, None
    x = np.maximum(np.asarray(sol.x), 0.0)
    return STABLE, float(np.linalg.norm(A @ x - w) / (np.linalg.norm(w) or 1.0)), x


def _margin_constraints(A: Array, h: Array) -> sp.csc_matrix:
    """The constraint matrix of the margin LP, built directly in CSC form.

    Variables ``(alpha_right, lambda_right, alpha_left, lambda_left)``; rows: ``[A | h]`` and
    ``[A | -h]`` (equalities), ``-alpha >= ...`` for both alphas, then the two caps on lambda.
    The same matrix as stacking the blocks with ``scipy.sparse`` (entry for entry, in the same
    order), without its overhead.
    """
    m, n = A.shape
    col, row = np.nonzero(A.T)  # nonzeros of A column by column, rows ascending
    vals = A[row, col]
    per_col = np.bincount(col, minlength=n)
    hr = np.nonzero(h)[0]
    # column j of alpha: A's nonzeros in column j, then -1 in its nonnegativity row
    a_start = np.concatenate([[0], np.cumsum(per_col + 1)])  # offsets of alpha columns within one block
    alpha_len = int(a_start[-1])
    lam_len = len(hr) + 1
    nnz = 2 * (alpha_len + lam_len)
    data = np.empty(nnz)
    indices = np.empty(nnz, np.int32)
    pos_a = a_start[col] + (np.arange(len(col)) - np.concatenate([[0], np.cumsum(per_col)])[col])
    ends = a_start[1:] - 1  # the -1 of each alpha column
    for side, (row0, sign) in enumerate(((0, 1.0), (m, -1.0))):
        base = side * (alpha_len + lam_len)
        data[base + pos_a] = vals
        indices[base + pos_a] = row0 + row
        data[base + ends] = -1.0
        indices[base + ends] = 2 * m + side * n + np.arange(n)
        lam0 = base + alpha_len
        data[lam0 : lam0 + len(hr)] = sign * h[hr]
        indices[lam0 : lam0 + len(hr)] = row0 + hr
        data[lam0 + len(hr)] = 1.0
        indices[lam0 + len(hr)] = 2 * m + 2 * n + side
    lens = np.concatenate([per_col + 1, [lam_len], per_col + 1, [lam_len]])
    indptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
    return sp.csc_matrix((data, indices, indptr), shape=(2 * m + 2 * n + 2, 2 * (n + 1)))


@functools.lru_cache(maxsize=64)
def _zero_objective(nv: int) -> sp.csc_matrix:
    """The all-zero quadratic term ``P`` of an LP in ``nv`` variables (clarabel copies it; never modified)."""
    return sp.csc_matrix((np.zeros(0), np.zeros(0, np.int32), np.zeros(nv + 1, np.int32)), shape=(nv, nv))


def margins(system: EquilibriumSystem, x0: Array | None = None) -> tuple[str, float, float]:
    """Solve the margin LP: ``(LP outcome, lambda_right, lambda_left)``.

    From a feasible ``x0 >= 0`` with ``A x0 = w`` (the NNLS certificate of the stability test; found
    here when not given), a few simplex pivots give both optima exactly, with a primal and a dual
    certificate (:mod:`.vertex`). Where they cannot, one clarabel call solves both directions as one
    block-diagonal LP (maximise ``lambda_right + lambda_left``); they are independent, so its optimum
    is the pair of individual optima.
    """
    A, w, h = system.A, system.w, system.h
    m, n = A.shape
    if n == 0:
        return LP_INFEASIBLE, 0.0, 0.0
    if x0 is None:
        _, _, x0 = feasible_point(A, w)
    if x0 is not None:
        exact = vertex_margins(A, h, w, x0, MARGIN_CAP)
        if exact is not None:
            return LP_SOLVED, exact[0], exact[1]
    return _clarabel_margins(A, w, h)


def _clarabel_margins(A: Array, w: Array, h: Array) -> tuple[str, float, float]:
    """:func:`margins` by one clarabel call."""
    m, n = A.shape
    nv = 2 * (n + 1)
    lam = [n, 2 * n + 1]
    Ac = _margin_constraints(A, h)
    b = np.concatenate([w, w, np.zeros(2 * n), np.full(2, MARGIN_CAP)])
    q = np.zeros(nv)
    q[lam] = -1.0
    cones = [clarabel.ZeroConeT(2 * m), clarabel.NonnegativeConeT(2 * n + 2)]
    try:
        sol = clarabel.DefaultSolver(_zero_objective(nv), q, Ac, b, cones, _settings()).solve()
    except Exception:  # noqa: BLE001
        return LP_FAILED, 0.0, 0.0
    outcome = _lp_outcome(sol)
    if outcome != LP_SOLVED:
        return outcome, 0.0, 0.0
    x = np.asarray(sol.x)
    return LP_SOLVED, max(0.0, float(x[lam[0]])), max(0.0, float(x[lam[1]]))


def solve(system: EquilibriumSystem, margin: bool = True, min_margin: float = 0.0) -> StabilityResult:
    """Decide stability (and optionally the margin) of assembled equilibrium matrices.

    With ``min_margin > 0`` an assembly counts as stable only if it also stands under the
    horizontal loads ``± min_margin h`` (:func:`robust_feasibility`).
    """
    n_if = len(system.interfaces)
    if system.A.shape[0] == 0:
        return StabilityResult(True, MARGIN_CAP if margin else 0.0, STABLE, 0.0, 0)
    if system.unsupported:
        return StabilityResult(False, 0.0, UNSTABLE, 1.0, n_if)
    forces = determinate.interface_forces(system.A)  # None unless statically determinate
    status, res, x = _robust_point(system.A, system.w, system.h, min_margin, forces)
    if status != STABLE or not margin:
        return StabilityResult(status == STABLE, 0.0, status, res, n_if)
    outcome, right, left = margins(system, x)
    if outcome != LP_SOLVED:
        # Feasible at lambda = 0 but the LP disagrees: numerical trouble, not stable.
        return StabilityResult(False, 0.0, SOLVER_FAILURE, res, n_if)
    return StabilityResult(True, min(right, left), STABLE, res, n_if, right, left)
