"""Safety: checks before every robot command, and collapse detection after every placement (paper §5.2).

Before a command :class:`Safety` checks, in the task frame (block units):

* the block's polygon lies inside the workspace limits (default: the construction space);
* the pose is finite and the shape known; the marker id is a block id not used yet;
* the path (:meth:`Safety.plan_approaches`), as ``robot/rapid/BBRL.mod`` commands it: from a
  via point at height ``via_z`` straight down to an approach point ``approach_height`` from the
  target, then straight to the target, and back the same way. The held block and every part of
  the gripper's outline (:class:`robot.gripper.Gripper`, data in ``conf/env/robot.yaml``) sweep
  both segments; no swept region may penetrate an observed block or an obstacle by more than
  ``clearance_tol``. The directions ``approach_angles_deg`` (0 = straight down, positive =
  coming from the +x side) are tried in order and the first clear one is taken, or the command
  is refused — the collision that made the paper's task 4 fail. The approach point must stay
  below ``max_approach_z``. :meth:`Safety.reachable` makes the same checks for a whole
  candidate set: the robot backend's action mask (:meth:`robot.backend.RobotBackend.admissible`),
  so that the policy is never offered a placement the robot cannot reach.

After a placement :func:`Safety.detect_collapse` compares the observed assembly with
the previous observation: a block that moved more than ``move_threshold`` (or turned
more than ``turn_threshold_deg``), or a new block observed that far from its commanded
pose (it fell off), is a collapse; optionally (``check_stability``) also an observed
structure that is not stable by :func:`bbrl.stability.check` with a tolerant contact model; the
environment ends the episode on it. Dry-run is the default of every live driver:
:class:`robot.rws.RwsDriver` refuses to move without ``live=True``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from bbrl import geometry as geo
from bbrl import stability
from bbrl.geometry import Array, Block, Pose
from robot.gripper import Gripper, swept_separation
from robot.markers import FIRST_REFERENCE_ID, is_block_id


class SafetyError(RuntimeError):
    """A command that must not be sent to the robot; the message says what is wrong."""


def angle_difference(a: float, b: float, period: float = 360.0) -> float:
    """Signed smallest difference ``a - b`` of two angles modulo ``period`` (degrees), in ``[-period/2, period/2)``."""
    return (a - b + period / 2.0) % period - period / 2.0


@dataclass(frozen=True)
class CollapseReport:
    """Whether the structure collapsed after a placement, and why."""

    collapsed: bool
    moved: dict[int, float] = field(default_factory=dict)  # marker id → displacement (block units) over threshold
    stable: bool | None = None  # tolerant RBE stability of the observed structure (None: not checked)
    status: str = ""  # stability status, or "invalid: …" for an impossible observation
    reason: str = ""


@dataclass(frozen=True)
class Safety:
    """Workspace limits, approach checks and collapse detection (all lengths in block units).

    Args:
        x_limits, z_limits: where a block's vertices may be (default: the construction space).
        approach_height: length of the straight approach path to the target.
        approach_angles_deg: approach directions tried in order, degrees from vertical (+: from +x).
        max_approach_z: the highest allowed approach point.
        clearance_tol: penetration of the swept path into observed blocks and obstacles that is tolerated
            (observed poses are noisy and placements are flush with neighbours).
        via_z: the height of the via point's TCP (the held block's centroid), straight above the
            approach point (``nViaZ``; the driver's ``via_z``); ``None``: only the approach segment is swept.
        gripper: the tools' outlines in the task plane (:class:`robot.gripper.Gripper`); ``None``:
            only the held block sweeps the path.
        move_threshold: a previously placed block that moved more than this is a collapse.
        turn_threshold_deg: one that turned more than this is a collapse.
        contact: the contact model of the workspace checks (``contact.min_clearance``) and of the optional
            RBE check of the observed structure (a tolerant one: observations are noisy).
        check_stability: run that RBE check of the observed structure (off by default in the
            config: whether blocks fell is judged from what moved — re-running RBE on noisy
            observations calls standing structures unstable).
    """

    x_limits: tuple[float, float] = (geo.X_MIN, geo.X_MAX)
    z_limits: tuple[float, float] = (geo.Z_MIN, geo.Z_MAX)
    approach_height: float = 1.0
    approach_angles_deg: tuple[float, ...] = (0.0, -30.0, 30.0, -60.0, 60.0)
    max_approach_z: float = 12.0
    clearance_tol: float = 0.05
    via_z: float | None = None
    gripper: Gripper | None = None
    move_threshold: float = 0.15
    turn_threshold_deg: float = 10.0
    contact: stability.ContactModel = stability.ContactModel(tol=0.03, angle_tol_deg=3.0)
    check_stability: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_limits", tuple(float(v) for v in self.x_limits))
        object.__setattr__(self, "z_limits", tuple(float(v) for v in self.z_limits))
        object.__setattr__(self, "approach_angles_deg", tuple(float(v) for v in self.approach_angles_deg))
        if not self.approach_angles_deg or any(abs(a) >= 90.0 for a in self.approach_angles_deg):
            raise ValueError(f"approach_angles_deg must be angles in (-90, 90), got {self.approach_angles_deg}")
        if len(self.x_limits) != 2 or self.x_limits[0] >= self.x_limits[1]:
            raise ValueError(f"x_limits must be (min, max) with min < max, got {self.x_limits}")
        if len(self.z_limits) != 2 or self.z_limits[0] >= self.z_limits[1]:
            raise ValueError(f"z_limits must be (min, max) with min < max, got {self.z_limits}")
        if not self.approach_height > 0:
            raise ValueError(f"approach_height must be positive, got {self.approach_height}")
        if self.via_z is not None and not (isinstance(self.via_z, int | float) and math.isfinite(self.via_z)):
            raise ValueError(f"via_z must be a finite height (block units) or null, got {self.via_z!r}")
        if self.gripper is not None and not isinstance(self.gripper, Gripper):
            raise ValueError(f"gripper must be a robot.gripper.Gripper or null, got {type(self.gripper).__name__}")
        if not self.clearance_tol >= 0:
            raise ValueError(f"clearance_tol must be nonnegative, got {self.clearance_tol}")
        if not self.move_threshold > 0:
            raise ValueError(f"move_threshold must be positive, got {self.move_threshold}")

    # --- before a command ---------------------------------------------------------------

    def check_pick(self, shape: str, marker_id: int, used_ids: Sequence[int] = ()) -> None:
        """Reject an unknown shape, a marker id that is not a block id, or one already in the structure."""
        if shape not in geo.SHAPES:
            raise SafetyError(f"pick: unknown shape {shape!r}; known shapes: {', '.join(geo.SHAPE_NAMES)}")
        if not is_block_id(marker_id):
            raise SafetyError(f"pick: marker id {marker_id} is not a block id (0..{FIRST_REFERENCE_ID - 1})")
        if marker_id in used_ids:
            raise SafetyError(f"pick: marker id {marker_id} is already on a placed block")

    def check_pose(self, shape: str, pose: Pose) -> None:
        """Reject a non-finite pose or a block that leaves the workspace limits."""
        if not all(math.isfinite(v) for v in (pose.x, pose.z, pose.theta)):
            raise SafetyError(f"place: pose ({pose.x}, {pose.z}, {pose.theta}) is not finite")
        poly = Block(shape, pose).polygon
        (x0, x1), (z0, z1) = self.x_limits, self.z_limits
        lo, hi = poly.min(0), poly.max(0)
        tol = self.contact.min_clearance
        if lo[0] < x0 - tol or hi[0] > x1 + tol or lo[1] < z0 - tol or hi[1] > z1 + tol:
            raise SafetyError(
                f"place: the {shape} at ({pose.x:.3f}, {pose.z:.3f}, {pose.theta:.1f}°) spans "
                f"x [{lo[0]:.3f}, {hi[0]:.3f}], z [{lo[1]:.3f}, {hi[1]:.3f}], outside the workspace "
                f"x [{x0:g}, {x1:g}], z [{z0:g}, {z1:g}]"
            )
        top = hi[1] + self.approach_height
        if top > self.max_approach_z:
            raise SafetyError(
                f"place: approach point {top:.3f} (block top + approach_height {self.approach_height:g}) "
                f"is above max_approach_z {self.max_approach_z:g}"
            )

    def approach_offset(self, angle_deg: float) -> tuple[float, float]:
        """The offset ``(dx, dz)`` from a target to its approach point for a direction (degrees from vertical)."""
        a = math.radians(angle_deg)
        return (self.approach_height * math.sin(a), self.approach_height * math.cos(a))

    def reachable(self, candidates: Sequence[Block], placed: Sequence[Block], obstacles: Array | None = None) -> Array:
        """Which ``candidates`` pass :meth:`check_pose` and have a clear path (:meth:`plan_approaches`); ``(n,)`` bool.

        The action mask's reachability (:meth:`robot.backend.RobotBackend.admissible`): the same
        checks as :meth:`check_command` makes after the choice, less the marker id's.
        """
        if not candidates:
            return np.zeros(0, bool)
        polys = np.stack([b.polygon for b in candidates])
        poses = np.array([(b.pose.x, b.pose.z, b.pose.theta) for b in candidates])
        ok = np.isfinite(poses).all(1)
        ok[ok] = self._inside(polys[ok])
        found = np.zeros(len(candidates), bool)
        if ok.any():
            idx = np.flatnonzero(ok)
            found[idx] = np.isfinite(self.plan_approaches([candidates[i] for i in idx], placed, obstacles)[:, 0])
        return ok & found

    def plan_approaches(
        self, blocks: Sequence[Block], placed: Sequence[Block], obstacles: Array | None = None
    ) -> Array:
        """For each block, the first approach offset ``(dx, dz)`` whose whole path is clear; NaN where none is.

        The path is the one ``robot/rapid/BBRL.mod`` commands: from the via point straight down
        to the approach point, then straight to the target (and back the same way without the
        block). The held block and every gripper part (:class:`robot.gripper.Gripper`) sweep it;
        it is clear when no swept region penetrates a placed block or an obstacle by more than
        ``clearance_tol``.
        """
        others = self._others(placed, obstacles)
        out = np.full((len(blocks), 2), np.nan)
        todo = np.arange(len(blocks))
        shapes = np.array([b.shape for b in blocks], dtype=object)
        poses = np.array([(b.pose.x, b.pose.z, b.pose.theta) for b in blocks], np.float64).reshape(-1, 3)
        for angle in self.approach_angles_deg:
            offset = np.asarray(self.approach_offset(angle))
            for shape in dict.fromkeys(shapes[todo]):
                idx = todo[shapes[todo] == shape]
                sep, _, _ = self._path_separation(shape, poses[idx], offset, others)
                clear = idx[sep.min(1, initial=np.inf) >= -self.clearance_tol]
                out[clear] = offset
            todo = todo[np.isnan(out[todo, 0])]
            if not len(todo):
                break
        return out

    def plan_approach(
        self, shape: str, pose: Pose, placed: Sequence[Block], obstacles: Array | None = None
    ) -> tuple[float, float]:
        """The first approach offset ``(dx, dz)`` whose path to ``pose`` (:meth:`plan_approaches`) is clear.

        Raises :class:`SafetyError` naming, for each direction tried, what is in the way, what hits it
        (the held block or a gripper part) and on which segment (the approach or the descent from the via point).
        """
        others = self._others(placed, obstacles)
        target = np.array([[pose.x, pose.z, pose.theta]])
        blocked = []
        for angle in self.approach_angles_deg:
            offset = self.approach_offset(angle)
            sep, which, labels = self._path_separation(shape, target, np.asarray(offset), others)
            if sep.size == 0 or sep.min() >= -self.clearance_tol:
                return offset
            j = int(np.argmin(sep[0]))
            part, segment = labels[int(which[0, j])]
            hit = f"hit by the {part} on the {segment} by {-sep[0, j]:.3f}"
            blocked.append(f"{angle:+g}°: {self._describe(j, placed)} {hit}")
        raise SafetyError(
            f"place: no clear approach to the {shape} at ({pose.x:.3f}, {pose.z:.3f}, {pose.theta:.1f}°) "
            f"with an approach of {self.approach_height:g} (clearance_tol {self.clearance_tol:g}); "
            "in the way: " + "; ".join(blocked)
        )

    def _describe(self, j: int, placed: Sequence[Block]) -> str:
        if j < len(placed):
            b = placed[j]
            return f"block {j} ({b.shape} at ({b.pose.x:.3f}, {b.pose.z:.3f}))"
        return f"obstacle {j - len(placed)}"

    @staticmethod
    def _others(placed: Sequence[Block], obstacles: Array | None) -> Array:
        """The placed blocks' polygons, then the obstacles' (all have 4 vertices): ``(n, 4, 2)``."""
        polys = [b.polygon for b in placed]
        if obstacles is not None and len(obstacles):
            polys.extend(np.asarray(obstacles, np.float64))
        return np.stack(polys) if polys else np.zeros((0, 4, 2))

    def _path_separation(
        self, shape: str, poses: Array, offset: Array, others: Array
    ) -> tuple[Array, Array, list[tuple[str, str]]]:
        """Separation of everything that moves from each of ``others`` along the commanded path.

        Returns ``(sep, which, labels)``: ``sep`` ``(n, m)`` the smallest over the moving parts and
        segments, ``which`` ``(n, m)`` the index into ``labels`` (part, segment) that attains it.
        """
        n = len(poses)
        if not len(others) or not n:
            return np.full((n, len(others)), np.inf), np.zeros((n, len(others)), int), []
        moving = [("held block", geo.transform(geo.SHAPES[shape].vertices, poses[:, 0], poses[:, 1], poses[:, 2]))]
        if self.gripper is not None:
            moving += [(f"gripper {name}", polys) for name, polys in self.gripper.outlines(shape, poses)]
        segments = [("approach", np.zeros((n, 2)), np.broadcast_to(offset, (n, 2)))]
        if self.via_z is not None:  # the descent from the via point, straight above the approach point
            rise = np.maximum(self.via_z - (poses[:, 1] + offset[1]), 0.0)
            down = np.stack([np.zeros(n), rise], -1)
            segments.append(("descent from the via point", np.broadcast_to(offset, (n, 2)), down))
        labels, seps = [], []
        for part, polys in moving:
            for segment, start, shift in segments:
                labels.append((part, segment))
                seps.append(swept_separation(polys + start[:, None, :], shift, others))
        stacked = np.stack(seps)  # (k, n, m)
        which = np.argmin(stacked, 0)
        return np.take_along_axis(stacked, which[None], 0)[0], which, labels

    def _inside(self, polys: Array) -> Array:
        """Whether each ``(n, v, 2)`` block lies in the workspace and its approach point under ``max_approach_z``."""
        (x0, x1), (z0, z1) = self.x_limits, self.z_limits
        lo, hi = polys.min(1), polys.max(1)
        tol = self.contact.min_clearance
        inside = (lo[:, 0] >= x0 - tol) & (hi[:, 0] <= x1 + tol) & (lo[:, 1] >= z0 - tol) & (hi[:, 1] <= z1 + tol)
        return inside & (hi[:, 1] + self.approach_height <= self.max_approach_z)

    def check_command(
        self,
        command: Block,
        marker_id: int,
        placed: Sequence[Block],
        used_ids: Sequence[int],
        obstacles: Array | None = None,
    ) -> tuple[float, float]:
        """All checks before one placement (pick, pose, path); returns the approach offset ``(dx, dz)``."""
        self.check_pick(command.shape, marker_id, used_ids)
        self.check_pose(command.shape, command.pose)
        return self.plan_approach(command.shape, command.pose, placed, obstacles)

    # --- after a placement ---------------------------------------------------------------

    def observed_stability(self, blocks: Sequence[Block]) -> tuple[bool, str]:
        """Tolerant RBE stability of observed blocks; an invalid observation (overlap, below floor) is not stable."""
        if not blocks:
            return True, stability.STABLE
        try:
            result = stability.check([b.polygon for b in blocks], self.contact, margin=False)
        except stability.InvalidAssemblyError as exc:
            return False, f"invalid: {exc}"
        return result.stable, result.status

    def detect_collapse(
        self,
        previous: Mapping[int, Block],
        observed: Mapping[int, Block],
        missed: Sequence[int] = (),
        commanded: Mapping[int, Block] | None = None,
    ) -> CollapseReport:
        """Compare the observation after a placement with the one before.

        ``previous`` holds each placed block's last observed pose by marker id; ``observed``
        every block of the structure now (the new one included; a block in ``missed`` keeps
        its previous pose and cannot count as moved); ``commanded`` the new block(s) by id,
        compared with where they were observed.
        """
        moved: dict[int, float] = {}
        for marker_id, before in {**previous, **(commanded or {})}.items():
            now = observed.get(marker_id)
            if now is None or marker_id in missed:
                continue
            dist = float(math.hypot(now.pose.x - before.pose.x, now.pose.z - before.pose.z))
            period = geo.SHAPES[before.shape].symmetry_deg
            turn = abs(angle_difference(now.pose.theta, before.pose.theta, period))
            if dist > self.move_threshold or turn > self.turn_threshold_deg:
                moved[marker_id] = dist
        stable, status = self.observed_stability(list(observed.values())) if self.check_stability else (None, "")
        reasons = []
        if moved:
            reasons.append(
                "moved: "
                + ", ".join(f"block {i} by {d:.3f}" for i, d in moved.items())
                + f" (> {self.move_threshold:g})"
            )
        if stable is False:
            reasons.append(f"observed structure not stable ({status})")
        return CollapseReport(bool(reasons), moved, stable, status, "; ".join(reasons))
