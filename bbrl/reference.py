"""An independent, straightforward cvxpy formulation of rigid-block equilibrium.

Used only to cross-check :mod:`bbrl.stability` (tests) and as the speed baseline of
``python -m bbrl.bench stability``. It differs from the production formulation on purpose:
explicit normal and tangential force variables per contact point with
``f_n >= 0, |f_t| <= mu f_n`` (instead of friction-cone rays), moments about the world
origin (instead of block centroids), the problem rebuilt from scratch on every call, and
a generic modelling layer (cvxpy with its default LP solver) instead of direct calls.
Contacts come from :func:`bbrl.geometry.interfaces`, which the tests check separately.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from bbrl import geometry as geo


def _setup(polygons: list[np.ndarray], mu: float, tol: float):
    ifs = geo.interfaces(polygons, tol)
    n = len(polygons)
    m = len(ifs)
    fn = cp.Variable((m, 2), nonneg=True)  # normal force at each interface endpoint
    ft = cp.Variable((m, 2))  # tangential force
    cons = [cp.abs(ft) <= mu * fn]
    fx = [0] * n
    fz = [0] * n
    mo = [0] * n
    for k in range(m):
        nrm = ifs.normal[k]
        tan = np.array([-nrm[1], nrm[0]])
        for e, p in enumerate((ifs.p0[k], ifs.p1[k])):
            fvec_x = fn[k, e] * nrm[0] + ft[k, e] * tan[0]
            fvec_z = fn[k, e] * nrm[1] + ft[k, e] * tan[1]
            torque = p[0] * fvec_z - p[1] * fvec_x
            for blk, sgn in ((int(ifs.b[k]), 1.0), (int(ifs.a[k]), -1.0)):
                if blk < 0:
                    continue
                fx[blk] = fx[blk] + sgn * fvec_x
                fz[blk] = fz[blk] + sgn * fvec_z
                mo[blk] = mo[blk] + sgn * torque
    weights = [geo.polygon_area(p) for p in polygons]
    cents = [geo.polygon_centroid(p) for p in polygons]
    supported = all(not isinstance(e, int) for e in fx)  # a block without any contact cannot stand
    return ifs, fx, fz, mo, weights, cents, cons, supported


def is_stable(polygons: list[np.ndarray], mu: float = 0.8, tol: float = geo.EXACT_TOL) -> bool:
    """Feasibility of equilibrium under compression and Coulomb friction (gravity only)."""
    ifs, fx, fz, mo, weights, cents, cons, supported = _setup(polygons, mu, tol)
    if not supported:
        return False
    for i, (w, c) in enumerate(zip(weights, cents, strict=True)):
        cons += [fx[i] == 0, fz[i] == w, mo[i] == c[0] * w]  # weight -w at c: torque -c_x w
    if len(ifs) == 0:
        return len(polygons) == 0
    prob = cp.Problem(cp.Minimize(0), cons)
    prob.solve()
    return prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def margin(polygons: list[np.ndarray], mu: float = 0.8, direction: float = 1.0, tol: float = geo.EXACT_TOL) -> float:
    """Largest uniform lateral acceleration factor (``direction`` +1 right, -1 left); 0 if unstable."""
    ifs, fx, fz, mo, weights, cents, cons, supported = _setup(polygons, mu, tol)
    if not supported:
        return 0.0
    lam = cp.Variable()
    for i, (w, c) in enumerate(zip(weights, cents, strict=True)):
        # contact forces balance gravity (0, -w) and the lateral load (direction * lam * w, 0) at c
        cons += [
            fx[i] == -direction * lam * w,
            fz[i] == w,
            mo[i] == c[0] * w + c[1] * direction * lam * w,
        ]
    prob = cp.Problem(cp.Maximize(lam), [*cons, lam <= 100.0])
    prob.solve()
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return 0.0
    return max(0.0, float(lam.value))
