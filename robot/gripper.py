"""The gripper as data, and the region a held block and the gripper sweep along a straight motion.

**Gripper.** The outline, in the task plane, of every part of the tool that reaches into the
layer of the blocks (the slab between the blocks' front and back faces), per tool (one tool
per shape, as ``tSquare``/``tTrapezoid`` in ``robot/rapid/BBRL.mod``). Each part is a convex
polygon in the *tool frame*, in millimetres: origin at the TCP (the held block's area
centroid on its front face), ``x`` and ``z`` along the block's own axes at ``theta = 0``.
The tool turns with the block (a block turn is a joint-6 turn), so a part turns with it:
by the smallest turn equivalent to ``theta`` under the shape's symmetry, the turn
:class:`robot.rws.WristConfig` takes when joint 6 is far from its limits (for a square that
is ``theta`` modulo 90°, so a square's outline should have the square's symmetry or lie
inside the block). Parts behind the layer (a flange and a wrist behind a block gripped on its
back face) cannot touch the structure and are left out. The values live in
``conf/env/robot.yaml`` (``env.backend.safety.gripper``): **measure them on your gripper**.

**Sweep.** A convex polygon ``P`` moved in a straight line by ``d`` covers the convex hull of
``P`` and ``P + d``. :func:`swept_separation` gives the separating-axis value of that region
from other convex polygons without building the hull: the hull's edge normals are among
``P``'s own face normals and the two normals of ``d``, and a separating-axis value over a
superset of the necessary axes is the same value (every axis gives a lower bound; the face
normals of both polygons attain the largest).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from bbrl import geometry as geo
from bbrl.geometry import Array

_EPS = 1e-12


@dataclass(frozen=True)
class GripperPart:
    """One convex part of a tool's outline: counter-clockwise vertices ``(v, 2)`` in the tool frame, block units."""

    name: str
    polygon: Array


@dataclass(frozen=True)
class Gripper:
    """The outline of each tool in the task plane (see the module docstring), given in millimetres.

    Args:
        block_size_mm: the side of the square block in millimetres (the task frame's unit).
        tools: shape name → part name → vertices ``[[x, z], ...]`` in mm (tool frame; convex,
            either orientation). Every shape needs an entry; an empty mapping is a tool of which
            nothing reaches into the block layer beyond the held block.
    """

    block_size_mm: float
    tools: Mapping[str, Mapping[str, Sequence[Sequence[float]]]]
    parts: Mapping[str, tuple[GripperPart, ...]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.block_size_mm, int | float) and math.isfinite(self.block_size_mm)):
            raise ValueError(f"gripper.block_size_mm must be a number, got {self.block_size_mm!r}")
        if self.block_size_mm <= 0:
            raise ValueError(f"gripper.block_size_mm must be positive, got {self.block_size_mm}")
        if not isinstance(self.tools, Mapping):
            raise ValueError(f"gripper.tools must map shape names to parts, got {self.tools!r}")
        unknown = sorted(set(self.tools) - set(geo.SHAPES))
        if unknown:
            raise ValueError(f"gripper.tools: unknown shape(s) {unknown}; known shapes: {', '.join(geo.SHAPE_NAMES)}")
        missing = [s for s in geo.SHAPE_NAMES if s not in self.tools]
        if missing:
            raise ValueError(f"gripper.tools: no tool for shape(s) {missing} (an empty mapping: nothing but the block)")
        parts = {}
        for shape in geo.SHAPE_NAMES:
            spec = self.tools[shape] or {}
            if not isinstance(spec, Mapping):
                raise ValueError(f"gripper.tools.{shape} must map part names to vertex lists, got {spec!r}")
            parts[shape] = tuple(
                GripperPart(str(name), _part_polygon(f"gripper.tools.{shape}.{name}", verts, self.block_size_mm))
                for name, verts in spec.items()
            )
        object.__setattr__(self, "parts", parts)

    def outlines(self, shape: str, poses: Array) -> list[tuple[str, Array]]:
        """Each part of the ``shape`` tool at the held block's poses ``(n, 3)`` (x, z, theta): ``(name, (n, v, 2))``."""
        poses = np.asarray(poses, np.float64).reshape(-1, 3)
        turn = wrist_turn(poses[:, 2], geo.SHAPES[shape].symmetry_deg)
        return [(p.name, geo.transform(p.polygon, poses[:, 0], poses[:, 1], turn)) for p in self.parts[shape]]


def wrist_turn(theta_deg: Array, symmetry_deg: float) -> Array:
    """The smallest turn equivalent to ``theta`` under the shape's symmetry, in ``[-symmetry/2, symmetry/2)``."""
    return (np.asarray(theta_deg, np.float64) + symmetry_deg / 2.0) % symmetry_deg - symmetry_deg / 2.0


def _part_polygon(where: str, verts: object, block_size_mm: float) -> Array:
    """Validated counter-clockwise convex vertices in block units; the error names the part."""
    try:
        poly = np.asarray(verts, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a list of [x, z] pairs in mm, got {verts!r}") from None
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        raise ValueError(f"{where}: expected at least 3 [x, z] pairs in mm, got {verts!r}")
    if not np.isfinite(poly).all():
        raise ValueError(f"{where}: vertices must be finite, got {verts!r}")
    area = geo.polygon_area(poly)
    if abs(area) < 1e-9:
        raise ValueError(f"{where}: the polygon has no area")
    if area < 0:
        poly = poly[::-1]
    edge = np.roll(poly, -1, 0) - poly
    cross = edge[:, 0] * np.roll(edge, -1, 0)[:, 1] - edge[:, 1] * np.roll(edge, -1, 0)[:, 0]
    if (cross < -1e-9).any():
        raise ValueError(f"{where}: the polygon is not convex; give a non-convex part as several convex parts")
    if (np.hypot(edge[:, 0], edge[:, 1]) < 1e-9).any():
        raise ValueError(f"{where}: repeated vertex")
    return np.ascontiguousarray(poly / block_size_mm)


def swept_separation(polys: Array, shift: Array, others: Array) -> Array:
    """Separating-axis value of each moving polygon's swept region from each other polygon.

    ``polys`` ``(s, v, 2)`` are counter-clockwise convex polygons, each moved in a straight
    line by ``shift`` ``(s, 2)`` (or one ``(2,)`` for all); ``others`` ``(n, w, 2)`` counter-clockwise
    convex polygons. Returns ``(s, n)``: as :func:`bbrl.geometry.separation` of the convex hull
    of ``P ∪ (P + shift)`` with each other polygon (positive: a gap; negative: the penetration).
    """
    polys = np.asarray(polys, np.float64)
    others = np.asarray(others, np.float64)
    shift = np.broadcast_to(np.asarray(shift, np.float64), (len(polys), 2))
    pts = np.concatenate([polys, polys + shift[:, None, :]], 1)  # (s, 2v, 2)
    own = geo.faces(polys).normal  # (s, v, 2)
    length = np.hypot(shift[:, 0], shift[:, 1])
    moving = length > _EPS
    perp = np.where(
        moving[:, None], np.stack([shift[:, 1], -shift[:, 0]], -1) / np.maximum(length, _EPS)[:, None], own[:, 0]
    )
    axes = np.concatenate([own, perp[:, None], -perp[:, None]], 1)  # (s, f, 2): the hull's normals among them
    # Gap along an axis u of the moving region: min over the other's vertices of u·b minus max over the region of u·a.
    reach = np.einsum("sfc,spc->sfp", axes, pts).max(-1)  # (s, f)
    near = np.einsum("sfc,nwc->sfnw", axes, others).min(-1)  # (s, f, n)
    gap_own = (near - reach[..., None]).max(1)  # (s, n)
    # The other's outward normals m: min over the region of m·a minus the face's offset m·start.
    f = geo.faces(others)
    offset = np.einsum("nwc,nwc->nw", f.normal, f.start)  # (n, w)
    low = np.einsum("nwc,spc->snwp", f.normal, pts).min(-1)  # (s, n, w)
    gap_other = (low - offset[None]).max(-1)  # (s, n)
    return np.maximum(gap_own, gap_other)
