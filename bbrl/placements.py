"""The finite action set of paper §4.1: face-to-face block placements with a few offsets.

A placement lays one face of a new block flush and anti-parallel against a face of a
placed block (or the floor) and slides it along that contact:

* **against a block face**: the new face's midpoint sits at the support face's midpoint
  shifted along the support face by one of ``offsets`` (default ``(-1, -0.5, 0, 0.5, 1)``
  block units). Half-block shifts put a unit face flush with the end of a trapezoid's long
  base and let a square overhang its support by half; whole-block shifts let a long base
  bridge two supports by half its length (a span or a keystone); all of them keep
  axis-aligned blocks on a half-unit lattice, so placements reached along different paths
  coincide and deduplicate. The three offsets ``(-0.5, 0, 0.5)`` left the spanning tasks
  (t08, t09, t15) unsolvable within 10 blocks; the five give about as many feasible
  placements per state (median 44 vs 39 at 5 blocks on random assemblies), because most
  of the extra ones are infeasible.
* **on the floor**: the new face's midpoint sits at ``x`` on a grid with ``floor_step``
  (default 0.5) from ``-4.5`` to ``4.5``; every face of every allowed shape may rest on it.

Candidates are enumerated in a deterministic order (floor placements by ``x``, then by
support block in placement order, support face, shape, new face, offset) and identical
polygons are removed, the first one kept. A placement is *valid* when the block lies in the
construction space, overlaps no placed block (touching is contact), and neither touches nor
overlaps an obstacle; it is *feasible* when it is valid and the assembly with it is stable
(:mod:`bbrl.stability`).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bbrl import geometry as geo
from bbrl.geometry import Array, Block, Pose
from bbrl.stability import SOLVER_FAILURE, ContactModel, StabilityContext

SHAPE_INDEX = {name: i for i, name in enumerate(geo.SHAPE_NAMES)}
FLOOR = -1


@dataclass(frozen=True)
class ActionSet:
    """Configuration of the finite placement set."""

    offsets: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    floor_step: float = 0.5
    floor_margin: float = 0.5  # first/last floor grid point from the space's walls

    @property
    def floor_x(self) -> Array:
        lo, hi = geo.X_MIN + self.floor_margin, geo.X_MAX - self.floor_margin
        n = int(math.floor((hi - lo) / self.floor_step + 1e-9)) + 1
        return lo + self.floor_step * np.arange(n)

    def __post_init__(self) -> None:
        if not self.offsets:
            raise ValueError("ActionSet.offsets must not be empty")
        if self.floor_step <= 0:
            raise ValueError(f"ActionSet.floor_step must be positive, got {self.floor_step}")


@dataclass(frozen=True)
class Placement:
    """One placement: the block it creates and how it was derived."""

    shape: str
    pose: Pose
    support: int  # index of the supporting block, FLOOR (-1) for the floor
    support_face: int
    face: int
    offset: float

    @property
    def block(self) -> Block:
        return Block(self.shape, self.pose)


@dataclass(frozen=True)
class Candidates:
    """A set of candidate placements as parallel arrays (length ``K``)."""

    shape: NDArray[np.int64]  # index into geometry.SHAPE_NAMES
    pose: Array  # (K, 3): x, z, theta (degrees, in [0, 360))
    polygon: Array  # (K, 4, 2)
    support: NDArray[np.int64]
    support_face: NDArray[np.int64]
    face: NDArray[np.int64]
    offset: Array

    def __len__(self) -> int:
        return len(self.shape)

    def subset(self, index: NDArray[np.int64] | NDArray[np.bool_]) -> Candidates:
        return Candidates(*(getattr(self, f)[index] for f in _FIELDS))

    def placement(self, i: int) -> Placement:
        x, z, th = self.pose[i]
        return Placement(
            geo.SHAPE_NAMES[int(self.shape[i])],
            Pose(float(x), float(z), float(th)),
            int(self.support[i]),
            int(self.support_face[i]),
            int(self.face[i]),
            float(self.offset[i]),
        )

    @staticmethod
    def concat(parts: list[Candidates]) -> Candidates:
        return Candidates(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))

    @staticmethod
    def empty() -> Candidates:
        return Candidates(
            np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4, 2)),
            np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0),
        )  # fmt: skip


_FIELDS = ("shape", "pose", "polygon", "support", "support_face", "face", "offset")


@functools.cache
def _shape_frames(shapes: tuple[str, ...]) -> tuple[Array, Array, Array, NDArray[np.int64], NDArray[np.int64]]:
    """Local frames of every (shape, face) of shapes with equal vertex counts; computed once.

    Returns the shape's vertices, the face midpoint, the face-normal angle (degrees), the
    shape index and the face index, one row per (shape, face).
    """
    verts, mids, angles, shape_idx, face_idx = [], [], [], [], []
    for name in shapes:
        v = geo.SHAPES[name].vertices
        local = geo.faces(v[None])
        verts += [v] * len(v)
        mids.append(local.midpoint[0])
        angles.append(np.degrees(np.arctan2(local.normal[0, :, 1], local.normal[0, :, 0])))
        shape_idx += [SHAPE_INDEX[name]] * len(v)
        face_idx += list(range(len(v)))
    out = (np.stack(verts), np.concatenate(mids), np.concatenate(angles), np.array(shape_idx), np.array(face_idx))
    for arr in out:
        arr.setflags(write=False)
    return out


#: Candidates whose rotation lies this close to 360 degrees get 0 (``np.isclose(theta, 360, atol=1e-9)``).
_FULL_TURN_TOL = 1e-9 + 1e-5 * 360.0


def _place_against(
    shapes: tuple[str, ...],
    mid: Array,
    tangent: Array,
    normal: Array,
    shifts: Array,
    support: Array,
    support_face: Array,
) -> Candidates:
    """Every face of each shape against support faces (``mid``, ``tangent``, ``normal``; (m, 2)) and shifts.

    ``shifts`` is ``(m, s)``: the displacement of the new face's midpoint along each support face.
    The shapes have equal vertex counts; candidates are laid out ``(m, shape, face, s)``.
    """
    verts, local_mid, ang_face, shape_idx, face_idx = _shape_frames(shapes)
    m, s = shifts.shape
    nj, nv = verts.shape[:2]  # (shape, face) pairs, vertices per shape
    # Rotation that maps the new face's outward normal onto the support's inward normal.
    ang_support = np.degrees(np.arctan2(normal[:, 1], normal[:, 0]))  # (m,)
    theta = np.mod(ang_support[:, None] + 180.0 - ang_face[None, :], 360.0)  # (m, nj)
    theta = np.where(np.abs(theta - 360.0) <= _FULL_TURN_TOL, 0.0, theta)
    rot = geo.rotation(theta)  # (m, nj, 2, 2)
    # rotated local face midpoints: the einsum "mfij,fj->mfi", written out
    face_mid = np.stack([rot[..., 0, 0] * local_mid[:, 0] + rot[..., 0, 1] * local_mid[:, 1],
                         rot[..., 1, 0] * local_mid[:, 0] + rot[..., 1, 1] * local_mid[:, 1]], -1)  # fmt: skip
    target = mid[:, None, :] + shifts[:, :, None] * tangent[:, None, :]  # (m, s, 2)
    centre = target[:, None, :, :] - face_mid[:, :, None, :]  # (m, nj, s, 2)
    # geo.transform, with the rotated vertices shared by every shift
    # the einsum "mfij,fvj->mfvi" of rot and verts, written out (the same arithmetic, faster)
    rx = rot[:, :, None, 0, 0] * verts[None, :, :, 0] + rot[:, :, None, 0, 1] * verts[None, :, :, 1]  # (m, nj, v)
    rz = rot[:, :, None, 1, 0] * verts[None, :, :, 0] + rot[:, :, None, 1, 1] * verts[None, :, :, 1]
    # vertices + centre, added on (m, nj, s, 2 v) rows (numpy broadcasts slowly over a last axis of 2)
    poly = np.stack([rx, rz], -1).reshape(m, nj, 1, 2 * nv) + np.tile(centre, nv)  # (m, nj, s, 2 v)
    k = m * nj * s
    grid = (m, nj, s)
    return Candidates(
        shape=np.broadcast_to(shape_idx[None, :, None], grid).reshape(k),
        pose=np.concatenate([centre.reshape(k, 2), np.broadcast_to(theta[:, :, None], grid).reshape(k, 1)], 1),
        polygon=poly.reshape(k, nv, 2),
        support=np.broadcast_to(support[:, None, None], grid).reshape(k).astype(np.int64, copy=False),
        support_face=np.broadcast_to(support_face[:, None, None], grid).reshape(k).astype(np.int64, copy=False),
        face=np.broadcast_to(face_idx[None, :, None], grid).reshape(k),
        offset=np.broadcast_to(shifts[:, None, :], grid).reshape(k),
    )


def _interleave_by_support(parts: list[Candidates], m: int) -> Candidates:
    """Block-face candidates of shape groups, each laid out ``(m, ...)``: ordered by support face, then group."""
    if len(parts) == 1:
        return parts[0]

    def field(name: str) -> Array:
        arrs = [getattr(p, name) for p in parts]
        per_support = [arr.reshape(m, len(arr) // m, *arr.shape[1:]) for arr in arrs]
        return np.concatenate(per_support, 1).reshape(-1, *arrs[0].shape[1:])

    return Candidates(*(field(f) for f in _FIELDS))


@functools.cache
def _sorted_offsets(actions: ActionSet) -> Array:
    out = np.sort(np.asarray(actions.offsets, np.float64), kind="stable")
    out.setflags(write=False)
    return out


@functools.cache
def _floor_candidates(shapes: tuple[str, ...], actions: ActionSet) -> tuple[Candidates, NDArray[np.int64]]:
    """The floor placements (they do not depend on the state), deduplicated, with their dedupe keys."""
    floor_x = actions.floor_x
    nfx = len(floor_x)
    floor_mid = np.stack([floor_x, np.zeros(nfx)], -1)
    floor_t = np.tile([1.0, 0.0], (nfx, 1))
    floor_n = np.tile([0.0, 1.0], (nfx, 1))
    floor_parts = [
        _place_against((s,), floor_mid, floor_t, floor_n, np.zeros((nfx, 1)), np.full(nfx, FLOOR), np.zeros(nfx))
        for s in shapes
    ]
    floor = _order_floor(floor_parts, nfx)
    floor = floor.subset(_first_occurrences(_dedupe_keys(floor)))
    keys = _dedupe_keys(floor)
    for arr in (*(getattr(floor, f) for f in _FIELDS), keys):
        arr.setflags(write=False)
    return floor, keys


def enumerate_candidates(polygons: Array, shapes: tuple[str, ...], actions: ActionSet = ActionSet()) -> Candidates:
    """All face-to-face and floor placements (before validity), deduplicated, in deterministic order."""
    floor, floor_keys = _floor_candidates(tuple(shapes), actions)
    n = len(polygons)
    if n == 0:
        return floor.subset(np.arange(len(floor)))  # a copy: the cached arrays are read-only
    f = geo.faces(polygons)
    mid = f.midpoint.reshape(-1, 2)
    tan = f.tangent.reshape(-1, 2)
    nrm = f.normal.reshape(-1, 2)
    nfaces = polygons.shape[1]
    support = np.repeat(np.arange(n), nfaces)
    support_face = np.tile(np.arange(nfaces), n)
    # Ordered by (support, support face, shape, face, offset): offsets ascending, shapes by index.
    offsets = _sorted_offsets(actions)
    shifts = np.broadcast_to(offsets, (len(mid), len(offsets)))
    ordered = sorted(shapes, key=SHAPE_INDEX.__getitem__)
    runs = [tuple(g) for _, g in itertools.groupby(ordered, key=lambda name: geo.SHAPES[name].n_faces)]
    parts = [_place_against(run, mid, tan, nrm, shifts, support, support_face) for run in runs]
    blocks = _interleave_by_support(parts, len(mid))
    allc = Candidates.concat([floor, blocks])
    keys = np.concatenate([floor_keys, _dedupe_keys(blocks)])
    return allc.subset(_first_occurrences(keys))


def _order_floor(parts: list[Candidates], nfx: int) -> Candidates:
    """Floor candidates ordered by grid x, then shape, then face."""
    allc = Candidates.concat(parts)
    # Each part is laid out (m = nfx, nf, s = 1): consecutive runs of nf share a grid position.
    grid_index = np.concatenate(
        [np.repeat(np.arange(nfx), geo.SHAPES[geo.SHAPE_NAMES[int(p.shape[0])]].n_faces) for p in parts]
    )
    order = np.lexsort((allc.face, allc.shape, grid_index))
    return allc.subset(order)


def _dedupe_keys(c: Candidates, decimals: int = 5) -> NDArray[np.int64]:
    """One integer row per candidate, equal for identical polygons of the same shape (any vertex order): ``(K, 1 + v)``.

    Coordinates are rounded to ``decimals``; each vertex becomes one integer, and the vertex
    cycle starts at its smallest one.
    """
    q = np.round(c.polygon * 10**decimals).astype(np.int64)  # (K, v, 2)
    key = q[..., 0] * (1 << 31) + q[..., 1]  # one integer per vertex (|q| < 2**30)
    start = key.argmin(1)
    v = key.shape[1]
    idx = (start[:, None] + np.arange(v)[None, :]) % v
    return np.concatenate([c.shape[:, None], np.take_along_axis(key, idx, 1)], 1)


#: Odd multipliers of a hash of key rows (wrapping int64 arithmetic); collisions are checked.
_HASH = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9, 0xD6E8FEB86659FD93,
                  0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53, 0x94D049BB133111EB, 0xBF58476D1CE4E5B9],
                 dtype=np.uint64).view(np.int64)  # fmt: skip


def _first_occurrences(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    """Indices of the rows of ``keys`` that did not occur before, in order.

    Rows are hashed to one integer each and sorted with their index in the low bits, so the
    first row of each hash group is its first occurrence; a collision (rows in one group that
    differ) falls back to an exact lexicographic sort.
    """
    k = len(keys)
    if k == 0:
        return np.zeros(0, np.int64)
    if keys.shape[1] <= len(_HASH):
        bits = max(1, (k - 1).bit_length())
        h = functools.reduce(np.add, [keys[:, i] * _HASH[i] for i in range(keys.shape[1])])  # wraps mod 2**64
        packed = np.sort(((h >> bits) << bits) | np.arange(k))
        idx = packed & ((1 << bits) - 1)
        start = np.ones(k, bool)
        start[1:] = (packed[1:] >> bits) != (packed[:-1] >> bits)
        first = idx[start]
        if (keys[idx] == keys[first[np.cumsum(start) - 1]]).all():
            return np.sort(first)
    order = np.lexsort(keys.T[::-1])  # stable: equal rows keep their order
    ranked = keys[order]
    new = np.ones(k, bool)
    new[1:] = (ranked[1:] != ranked[:-1]).any(1)
    return np.sort(order[new])


def dedupe(c: Candidates, decimals: int = 5) -> Candidates:
    """Drop candidates whose polygon (same shape, any vertex order) already occurred; keep order."""
    if len(c) == 0:
        return c
    return c.subset(_first_occurrences(_dedupe_keys(c, decimals)))


@functools.cache
def _separation_bound(shape_index: int) -> float:
    return geo.separation_bound(geo.SHAPES[geo.SHAPE_NAMES[shape_index]].vertices[None])


def valid_mask(
    c: Candidates,
    polygons: Array,
    obstacles: Array,
    penetration: float = geo.EXACT_TOL,
    clearance: float | None = None,
) -> NDArray[np.bool_]:
    """Validity of each candidate: inside the space, no overlap with blocks, no obstacle contact.

    Placed blocks need a separation ``>= -penetration``, obstacles ``> clearance``, and the space's
    bounds may be passed by ``clearance`` (None: ``penetration``; the :class:`ContactModel` fields of
    the same names). The separating-axis test
    runs only on pairs whose bounding boxes are close enough for the answer to be in doubt;
    the others are decided by the box gap (:func:`bbrl.geometry.separation_bound`; candidate
    polygons are rigid copies of their shape, so the shapes' bound holds).
    """
    clearance = penetration if clearance is None else clearance
    boxes = geo.bounding_boxes(c.polygon)
    ok = geo.inside_space(c.polygon, clearance, boxes)
    if len(c) == 0:
        return ok
    present = np.nonzero(np.bincount(c.shape, minlength=len(geo.SHAPE_NAMES)))[0]
    bound = min(_separation_bound(int(s)) for s in present)
    for others, is_obstacle in ((polygons, False), (obstacles, True)):  # the block test rejects the most
        if len(others) == 0 or not ok.any():
            continue
        idx = np.nonzero(ok)[0]
        gap = geo.box_gaps((boxes[0][idx], boxes[1][idx]), geo.bounding_boxes(others))
        threshold = clearance if is_obstacle else -penetration
        decided = (gap > 0) & (gap * bound > threshold + 1e-9)
        i, j = np.nonzero(~decided)
        if len(i) == 0:
            continue
        apart = geo.separation_exceeds(c.polygon[idx], others, i, j, threshold, strict=is_obstacle)
        ok[idx[i[~apart]]] = False
    return ok


def is_valid(
    poly: Array,
    polygons: Array,
    obstacles: Array,
    penetration: float = geo.EXACT_TOL,
    clearance: float | None = None,
) -> bool:
    """Validity of one block polygon against an assembly and obstacles (same rules as :func:`valid_mask`)."""
    clearance = penetration if clearance is None else clearance
    one = poly[None]
    if not geo.inside_space(one, clearance)[0]:
        return False
    if len(obstacles) and not (geo.separation(one, obstacles) > clearance).all():
        return False
    return not (len(polygons) and not (geo.separation(one, polygons) >= -penetration).all())


@dataclass(frozen=True)
class FeasibleSet:
    """Feasible placements of a state, with counts of what the enumeration rejected."""

    candidates: Candidates
    n_enumerated: int
    n_valid: int
    n_solver_failures: int

    def __len__(self) -> int:
        return len(self.candidates)


def feasible_placements(
    polygons: Array,
    shapes: tuple[str, ...],
    obstacles: Array,
    actions: ActionSet = ActionSet(),
    contact: ContactModel = ContactModel(),
) -> FeasibleSet:
    """Feasible placements after an assembly of ``polygons`` ``(n, 4, 2)`` (assumed standing)."""
    polygons = np.asarray(polygons, np.float64).reshape(-1, 4, 2)
    cands = enumerate_candidates(polygons, shapes, actions)
    valid = cands.subset(
        np.nonzero(valid_mask(cands, polygons, obstacles, contact.max_penetration, contact.min_clearance))[0]
    )
    if len(valid) == 0:
        return FeasibleSet(valid, len(cands), 0, 0)
    ctx = StabilityContext(polygons, contact)
    stable, statuses = ctx.check_candidates(valid.polygon)
    failures = sum(s == SOLVER_FAILURE for s in statuses)
    return FeasibleSet(valid.subset(np.nonzero(stable)[0]), len(cands), len(valid), failures)
