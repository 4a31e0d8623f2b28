"""ArUco marker layout of the cell: one marker per block front face, fixed reference markers (paper §4.3).

Everything here is in the task plane (block units, ``x`` right, ``z`` up, floor at ``z = 0``)
as seen from the camera, which looks at the blocks' front faces. A marker's corners are
listed in ArUco's order — top-left, top-right, bottom-right, bottom-left of the printed
marker — which in the plane (``z`` up) is ``(-s/2, +s/2), (+s/2, +s/2), (+s/2, -s/2),
(-s/2, -s/2)`` around its centre before rotation.

* **Block markers** (ids ``0 … 39``): a square of side ``marker_size`` glued to the block's
  front face, centred on the block's centroid (plus an optional ``marker_offset`` in the
  block's own frame) and rotated with the block. The default side 0.6 fits both shapes
  with a white margin (the trapezoid's height is only √3/2).
* **Reference markers** (ids ``40 … 49``): fixed in the face plane at known task-frame
  positions (by default four below the floor on the table's front edge and two on
  each side of the construction space); they define the image → plane homography.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from bbrl.geometry import Array, Pose, rotation

#: The ArUco dictionary of every marker in the cell.
ARUCO_DICT = cv2.aruco.DICT_4X4_50
#: Ids ``0 … FIRST_REFERENCE_ID - 1`` are blocks; the rest of the dictionary is for reference markers.
FIRST_REFERENCE_ID = 40
DICTIONARY_SIZE = 50
#: The default side of a block marker (block units).
DEFAULT_MARKER_SIZE = 0.6
#: Cells across a 4×4 marker including its one-cell black border.
MARKER_CELLS = 6


def dictionary() -> cv2.aruco.Dictionary:
    """The predefined ArUco dictionary used by the cell (``DICT_4X4_50``)."""
    return cv2.aruco.getPredefinedDictionary(ARUCO_DICT)


def square_corners(size: float) -> Array:
    """Corners ``(4, 2)`` of a marker of side ``size`` centred at the origin, ArUco order (TL, TR, BR, BL)."""
    h = 0.5 * float(size)
    return np.array([[-h, h], [h, h], [h, -h], [-h, -h]], dtype=np.float64)


@dataclass(frozen=True)
class ReferenceMarker:
    """A fixed marker in the face plane: ArUco id, centre ``(x, z)`` and side ``size`` (block units)."""

    id: int
    x: float
    z: float
    size: float = 0.8

    def __post_init__(self) -> None:
        if not FIRST_REFERENCE_ID <= self.id < DICTIONARY_SIZE:
            raise ValueError(
                f"reference marker id {self.id} outside {FIRST_REFERENCE_ID}..{DICTIONARY_SIZE - 1} "
                f"(ids below {FIRST_REFERENCE_ID} are block markers)"
            )
        if not self.size > 0:
            raise ValueError(f"reference marker {self.id}: size must be positive, got {self.size}")

    @property
    def corners(self) -> Array:
        """Its four corners in the task plane, ArUco order."""
        return square_corners(self.size) + np.array([self.x, self.z])


#: The default fixed markers: four on the table's front edge below the floor, two per side.
DEFAULT_REFERENCES: tuple[ReferenceMarker, ...] = (
    ReferenceMarker(40, -4.5, -0.6),
    ReferenceMarker(41, -1.5, -0.6),
    ReferenceMarker(42, 1.5, -0.6),
    ReferenceMarker(43, 4.5, -0.6),
    ReferenceMarker(44, -5.9, 2.0),
    ReferenceMarker(45, -5.9, 6.0),
    ReferenceMarker(46, 5.9, 2.0),
    ReferenceMarker(47, 5.9, 6.0),
)


def parse_references(references: Iterable[object] | None) -> tuple[ReferenceMarker, ...]:
    """Reference markers from plain config values: ``ReferenceMarker``, ``[id, x, z(, size)]`` or mappings.

    ``None`` gives :data:`DEFAULT_REFERENCES`. Ids must be unique.
    """
    if references is None:
        return DEFAULT_REFERENCES
    out = []
    for i, r in enumerate(references):
        if isinstance(r, ReferenceMarker):
            out.append(r)
        elif hasattr(r, "keys"):
            out.append(ReferenceMarker(int(r["id"]), float(r["x"]), float(r["z"]), float(r.get("size", 0.8))))
        else:
            vals = list(r)  # type: ignore[call-overload]
            if len(vals) not in (3, 4):
                raise ValueError(f"references[{i}]: expected [id, x, z] or [id, x, z, size], got {vals!r}")
            out.append(ReferenceMarker(int(vals[0]), *map(float, vals[1:])))
    ids = [r.id for r in out]
    if len(set(ids)) != len(ids):
        raise ValueError(f"reference marker ids must be unique, got {ids}")
    return tuple(out)


@dataclass(frozen=True)
class MarkerLayout:
    """Where markers sit: block markers (size, offset in the block frame) and the reference markers."""

    marker_size: float = DEFAULT_MARKER_SIZE
    marker_offset: tuple[float, float] = (0.0, 0.0)
    references: tuple[ReferenceMarker, ...] = DEFAULT_REFERENCES

    def __post_init__(self) -> None:
        if not self.marker_size > 0:
            raise ValueError(f"marker_size must be positive (block units), got {self.marker_size}")

    @staticmethod
    def from_args(
        marker_size: float = DEFAULT_MARKER_SIZE,
        marker_offset: Sequence[float] = (0.0, 0.0),
        references: Iterable[object] | None = None,
    ) -> MarkerLayout:
        """Build a layout from plain (Hydra-friendly) arguments."""
        off = tuple(float(v) for v in marker_offset)
        if len(off) != 2:
            raise ValueError(f"marker_offset must be (dx, dz), got {marker_offset!r}")
        return MarkerLayout(float(marker_size), (off[0], off[1]), parse_references(references))

    @property
    def reference_ids(self) -> tuple[int, ...]:
        return tuple(r.id for r in self.references)

    def reference(self, marker_id: int) -> ReferenceMarker:
        for r in self.references:
            if r.id == marker_id:
                return r
        raise KeyError(f"no reference marker with id {marker_id}")

    @property
    def block_marker_local(self) -> Array:
        """The block marker's corners ``(4, 2)`` in the block's local frame (centroid at the origin)."""
        return square_corners(self.marker_size) + np.asarray(self.marker_offset)

    def block_marker_corners(self, pose: Pose) -> Array:
        """The block marker's corners ``(4, 2)`` in the task plane for a block at ``pose``."""
        return self.block_marker_local @ rotation(pose.theta).T + np.array([pose.x, pose.z])


def is_block_id(marker_id: int) -> bool:
    """Whether an ArUco id belongs to a block (not a reference marker)."""
    return 0 <= marker_id < FIRST_REFERENCE_ID
