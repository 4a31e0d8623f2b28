"""The public stability check on user-supplied polygons, with input validation.

The common case (valid polygons of one vertex count, nothing to merge) is validated and
assembled in one pass by :mod:`.fast`; everything else takes the general path here, which
validates all polygons at once where it can (one array when they have equal vertex counts) and
polygon by polygon where one fails a test or has redundant vertices to merge, saying what is
wrong with it. Both give the same matrices.
"""

from __future__ import annotations

import numpy as np

from bbrl import geometry as geo
from bbrl.geometry import Array
from bbrl.stability import fast
from bbrl.stability.contact import ContactModel
from bbrl.stability.equilibrium import equilibrium_matrices
from bbrl.stability.solver import MARGIN_CAP, STABLE, StabilityResult, solve

#: Turns (cross products of consecutive edges) at most this small are straight: the vertex is redundant.
STRAIGHT = 1e-12


_PAPER_RBE = ContactModel()  # the default (a frozen value; built once)


class InvalidAssemblyError(ValueError):
    """Input polygons that do not form a valid assembly (the message says why)."""


def _turns(arr: Array) -> tuple[Array, Array]:
    """Cross and dot products of the edges into and out of each vertex of ``(..., v, 2)`` polygons."""
    edge = np.concatenate((arr[..., 1:, :], arr[..., :1, :]), -2) - arr  # edge k: vertex k to k + 1
    into = np.concatenate((edge[..., -1:, :], edge[..., :-1, :]), -2)  # edge k - 1: into vertex k
    cross = into[..., 0] * edge[..., 1] - into[..., 1] * edge[..., 0]
    dot = into[..., 0] * edge[..., 0] + into[..., 1] * edge[..., 1]
    return cross, dot


def _merge_straight(i: int, arr: Array) -> Array:
    """Drop repeated vertices and vertices on a straight edge; raise if a reflex (or spike) vertex remains."""
    while len(arr) > 3:
        cross, dot = _turns(arr)
        redundant = np.nonzero((np.abs(cross) <= STRAIGHT) & (dot >= 0))[0]
        if len(redundant) == 0:
            break
        arr = np.delete(arr, redundant[0], 0)
    cross, _ = _turns(arr)
    bad = np.nonzero(cross <= STRAIGHT)[0]
    if len(bad):
        x, z = arr[bad[0]]
        raise InvalidAssemblyError(f"polygon {i}: not convex (reflex vertex at ({x:g}, {z:g}))")
    return arr


def _polygon(i: int, poly: object, tol: float) -> Array:
    try:
        arr = np.asarray(poly, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidAssemblyError(f"polygon {i}: vertices must be [x, z] number pairs") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidAssemblyError(f"polygon {i}: vertices must be [x, z] number pairs, got shape {arr.shape}")
    if len(arr) < 3:
        raise InvalidAssemblyError(f"polygon {i}: needs at least 3 vertices, got {len(arr)}")
    if not np.isfinite(arr).all():
        raise InvalidAssemblyError(f"polygon {i}: vertices must be finite numbers (found NaN or infinity)")
    area = geo.polygon_area(arr)
    if abs(area) <= 1e-12:
        raise InvalidAssemblyError(f"polygon {i}: zero area")
    if area < 0:
        arr = arr[::-1].copy()
    arr = _merge_straight(i, arr)
    if arr[:, 1].min() < -tol:
        raise InvalidAssemblyError(f"polygon {i}: lies below the floor (min z = {arr[:, 1].min():g})")
    return arr


def _stacked(polygons: list | tuple | Array, tol: float) -> tuple[Array, Array, geo.Faces] | None:
    """All polygons as one ``(n, v, 2)`` array, with areas and faces, when the polygon-by-polygon path would pass them.

    That is: equal vertex counts, every test of :func:`_polygon` passed, nothing to merge.
    Else None, and that path decides.
    """
    try:
        arr = np.asarray(polygons, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 3 or arr.shape[1] < 3 or arr.shape[2] != 2 or not np.isfinite(arr).all():
        return None
    area = geo.polygon_dot_areas(arr)
    if not area.min() > 1e-12:  # some polygon clockwise or of zero area (one test for the common case)
        if (np.abs(area) <= 1e-12).any():
            return None
        arr = np.where((area < 0)[:, None, None], arr[:, ::-1], arr)
        area = geo.polygon_dot_areas(arr)  # the areas of the reoriented polygons, as the general path has them
    if arr[..., 1].min() < -tol:
        return None  # below the floor: an error to report
    f = geo.faces(arr)
    edge = f.end - f.start  # :func:`_turns`'s edges
    into = np.concatenate((edge[:, -1:], edge[:, :-1]), 1)
    if (into[..., 0] * edge[..., 1] - into[..., 1] * edge[..., 0] <= STRAIGHT).any():
        return None  # redundant vertices to merge, or a reflex vertex to report
    return arr, area, f


def _no_overlap(groups: list[tuple[Array, np.ndarray]], tol: float) -> None:
    """Raise for the first overlapping pair, in the order of the polygon groups and their indices."""
    for gi, (pa, ia) in enumerate(groups):
        box_a = geo.bounding_boxes(pa)
        for pb, ib in groups[gi:]:
            gap = geo.box_gaps(box_a, box_a if pb is pa else geo.bounding_boxes(pb))
            # disjoint boxes: the polygons are apart, by at least the box gap times separation_bound
            least = 1e-9 - tol
            bound = min(geo.separation_bound(pa), geo.separation_bound(pb)) if least > 0 else 1.0
            doubt = ~((gap > 0) & (gap * bound > least))
            if pb is pa:
                doubt &= np.triu(np.ones(doubt.shape, bool), 1)  # each pair once, i < j
            r, c = np.nonzero(doubt)
            if len(r) == 0:
                continue
            hit = np.nonzero(~geo.separation_exceeds(pa, pb, r, c, -tol, strict=False))[0]
            if len(hit):
                r, c = r[hit[0]], c[hit[0]]
                sep = float(geo.paired_separation(pa[r : r + 1], pb[c : c + 1])[0])
                i, j = sorted((int(ia[r]), int(ib[c])))
                raise InvalidAssemblyError(f"polygons {i} and {j} overlap (penetration {-sep:.3g})")


def _validated(polygons: object, tol: float) -> Array | list[Array]:
    """:func:`validate_polygons`, as one ``(n, v, 2)`` array where the polygons allow it."""
    if isinstance(polygons, np.ndarray):
        polygons = list(polygons)
    if not isinstance(polygons, (list, tuple)):
        raise InvalidAssemblyError("'polygons' must be a list of polygons, each a list of [x, z] vertices")
    stacked = _stacked(polygons, tol) if polygons else None
    out = stacked[0] if stacked is not None else [_polygon(i, p, tol) for i, p in enumerate(polygons)]
    _no_overlap(geo.group_by_vertex_count(out), tol)
    return out


def validate_polygons(polygons: object, tol: float = geo.EXACT_TOL) -> list[Array]:
    """Check and normalise input polygons; raise :class:`InvalidAssemblyError` saying what is wrong.

    Accepts a list of vertex lists ``[[x, z], ...]``; clockwise polygons are reoriented, and
    repeated vertices and vertices on a straight edge are merged (a square given with a fifth
    vertex on one side is a square). A reflex vertex is an error naming the polygon.
    """
    return list(_validated(polygons, tol))


def check(polygons: list | Array, contact: ContactModel | None = None, *, margin: bool = True) -> StabilityResult:
    """Stability of an assembly of convex polygons (vertex lists ``[[x, z], ...]``, floor at z = 0).

    ``contact`` defaults to :class:`ContactModel` ``()`` (the paper's RBE, mu = 0.8).
    Raises :class:`InvalidAssemblyError` for invalid input (too few vertices, zero area,
    non-convex, overlapping, below the floor, NaN). ``margin=False`` skips the margin LP.
    """
    contact = _PAPER_RBE if contact is None else contact
    if not isinstance(contact, ContactModel):
        raise InvalidAssemblyError(f"'contact' must be a ContactModel, got {type(contact).__name__}")
    system = fast.system(polygons, contact)
    if system is None:
        polys = _validated(polygons, contact.max_penetration)
        if len(polys) == 0:
            return StabilityResult(True, MARGIN_CAP if margin else 0.0, STABLE)
        system = equilibrium_matrices(polys, contact)
    return solve(system, margin=margin, min_margin=contact.min_margin)
