"""Rigid-block equilibrium (RBE) of 2D dry-stacked assemblies (paper §3.2; Whiting et al. 2009, 2012).

Every contact interface (two faces lying flush, or a face on the floor) carries a force at
each of its two endpoints. A force ``f = f_n n + f_t t`` is compressive and within the
Coulomb cone, ``f_n >= 0`` and ``|f_t| <= mu f_n``. In 2D that cone is exactly the set of
nonnegative combinations of its two edge rays ``n + mu t`` and ``n - mu t``, so with one
variable ``alpha >= 0`` per endpoint and ray, the equilibrium of every block (forces in x
and z, moment about its centroid) against its weight is::

    find alpha >= 0   such that   A alpha = w                                   (RBE)

``A`` has three rows per block and four columns per interface; ``w`` holds each block's
weight (density × area, g = 1) in its vertical-force row. The assembly is *stable* when
(RBE) is feasible, decided as ``min_{alpha >= 0} ||A alpha - w||_2 <= RTOL * ||w||_2`` by
nonnegative least squares (an exact active-set method) with ``RTOL = 1e-6``: equilibrium
holds to a millionth of the total weight. If NNLS fails to converge, clarabel decides the
same feasibility LP.

The *margin* is the largest uniform horizontal acceleration factor the structure resists.
With ``h`` holding each block's weight in its horizontal-force row::

    lambda_right = max { lambda : A alpha + lambda h = w, alpha >= 0 }
    lambda_left  = max { lambda : A alpha - lambda h = w, alpha >= 0 }

and ``margin = min(lambda_right, lambda_left)``, solved exactly by a few simplex pivots from
the NNLS solution of the stability test (a vertex at ``lambda = 0``), each optimum proved by a
primal and a dual certificate (:mod:`.vertex`); where they cannot prove it, as one linear
program by clarabel called directly on the assembled matrices. One ``w x h`` block on the floor has
``margin = min(w / h, mu)``; ``margin ≈ 0`` is marginally stable; an unstable assembly
reports ``margin = 0``; the empty assembly reports the cap ``MARGIN_CAP``.

*Robust stability*: with a :class:`ContactModel` whose ``min_margin`` is positive, an
assembly is stable only if (RBE) also holds with ``w ± min_margin h`` on the right-hand
side (it resists a horizontal acceleration of ``min_margin · g`` either way); ``inset``
shrinks every contact segment; ``side_mu`` is the friction coefficient of side contacts
(faces steeper than ``side_normal_z`` says; the config's default: every face that is not
horizontal). :class:`ContactModel`'s field defaults are the paper's RBE (no margin, no inset,
``side_mu = mu``); the config's default (``physics=robust``) is stricter.

Layout (compas_cra's setup-vs-solve split): :mod:`.equilibrium` builds the matrices,
:mod:`.solver` decides them (:mod:`.vertex`: the margin's pivots; :mod:`.determinate`: assemblies
with as many interfaces as blocks certified by two linear solves, where NNLS would say stable),
:mod:`.check` validates user
input (:mod:`.fast`: the common case validated and assembled in one pass, the same matrices),
:mod:`.context` checks many candidate blocks against one assembly (the feasible-set hot path;
:mod:`.cone` decides the candidates' small 3-row problems in batch by certificates),
``python -m bbrl.stability FILE.json`` is the CLI. A solver failure never raises: it is the status
``"solver_failure"``, counted, and treated as not stable.
"""

from bbrl.stability.check import InvalidAssemblyError, check, validate_polygons
from bbrl.stability.contact import ContactModel
from bbrl.stability.context import StabilityContext
from bbrl.stability.equilibrium import EquilibriumSystem, equilibrium_matrices, interface_columns
from bbrl.stability.solver import (
    LP_FAILED,
    LP_INFEASIBLE,
    LP_SOLVED,
    MARGIN_CAP,
    RTOL,
    SOLVER_FAILURE,
    STABLE,
    UNSTABLE,
    StabilityResult,
    feasibility,
    feasibility_lp,
    margins,
    robust_feasibility,
    solve,
)

__all__ = [
    "LP_FAILED",
    "LP_INFEASIBLE",
    "LP_SOLVED",
    "MARGIN_CAP",
    "RTOL",
    "SOLVER_FAILURE",
    "STABLE",
    "UNSTABLE",
    "ContactModel",
    "EquilibriumSystem",
    "InvalidAssemblyError",
    "StabilityContext",
    "StabilityResult",
    "check",
    "equilibrium_matrices",
    "feasibility",
    "feasibility_lp",
    "interface_columns",
    "margins",
    "robust_feasibility",
    "solve",
    "validate_polygons",
]
