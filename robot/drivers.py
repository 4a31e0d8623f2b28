"""Drivers: what moves the blocks — a simulated cell, a dry run, or the ABB arm (paper §4.3).

A :class:`Driver` executes the four motions of one placement: ``pick(shape, marker_id)``
at the pick station, ``place(pose)`` at a task-frame pose (block units), ``retreat()``
and ``home()``. Implementations:

* :class:`SimDriver` — a ground-truth :class:`~robot.world.World` with seeded Gaussian
  placement noise, a constant bias, random pick failures and a collapse model; the
  :class:`~robot.cameras.SyntheticCamera` renders its true world.
* :class:`DryRunDriver` — logs every command it would send and moves nothing; it keeps
  the commanded blocks so that a synthetic camera can still draw them.
* :class:`robot.rws.RwsDriver` — the ABB CRB 15000 over RWS 2.0 (see :mod:`robot.rws`).
"""

from __future__ import annotations

import abc
import logging

import numpy as np

from bbrl import geometry as geo
from bbrl.geometry import Block, Pose
from robot.world import PlacedBlock, World

log = logging.getLogger(__name__)


class DriverError(RuntimeError):
    """A driver could not carry out a command (wrong sequence, hardware fault)."""


class PickError(DriverError):
    """The gripper failed to pick a block (no vacuum, no block at the station); the command may be retried."""


class Driver(abc.ABC):
    """The motions of one placement. Poses are task-frame poses in block units (:class:`bbrl.geometry.Pose`)."""

    #: Whether commands physically move blocks (False for a dry run: the camera then sees nothing new).
    moves_blocks: bool = True

    @abc.abstractmethod
    def pick(self, shape: str, marker_id: int) -> None:
        """Pick a block of ``shape`` carrying ArUco marker ``marker_id``; raises :class:`PickError` on failure."""

    @abc.abstractmethod
    def place(self, pose: Pose, approach: tuple[float, float] | None = None) -> None:
        """Put the held block down at ``pose`` (task frame, block units) and release it.

        ``approach`` is the offset ``(dx, dz)`` (block units) from the target to the point the
        block is lowered from in a straight line (:meth:`robot.safety.Safety.plan_approach`);
        ``None`` is straight down from the driver's default height.
        """

    @abc.abstractmethod
    def retreat(self) -> None:
        """Move the gripper away from the structure, clear of the camera's view."""

    @abc.abstractmethod
    def home(self) -> None:
        """Go to the home position."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the connection or hardware."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Start a new episode with an empty workspace (a real cell needs the operator to clear it)."""

    def seed(self, seed: int | None) -> None:  # noqa: B027 - optional hook
        """Seed any randomness of the driver."""


def _check_shape(shape: str) -> None:
    if shape not in geo.SHAPES:
        raise ValueError(f"unknown shape {shape!r}; known shapes: {', '.join(geo.SHAPE_NAMES)}")


class SimDriver(Driver):
    """A simulated cell: noisy placements into a ground-truth world that can collapse.

    ``place`` lands the held block at the commanded pose plus seeded Gaussian noise
    (``noise_xz`` block units on ``x`` and ``z``, ``noise_theta_deg`` degrees on ``theta``)
    plus a constant bias (``bias_xz``, ``bias_theta_deg``); with ``settle`` it then comes to
    rest on its support (which removes the vertical part of the noise, and the tilt of a
    block lying on a face relative to that face), and if the true
    structure is unstable by :func:`bbrl.stability.check` (contact tolerance ``tol``,
    ``angle_tol_deg``) the unstable blocks fall (:class:`~robot.world.World`). ``pick``
    fails with probability ``pick_failure_prob`` (:class:`PickError`).

    Args:
        noise_xz: standard deviation of the position noise (block units).
        noise_theta_deg: standard deviation of the rotation noise (degrees).
        bias_xz: constant position offset ``(dx, dz)`` (block units), e.g. a TCP calibration error.
        bias_theta_deg: constant rotation offset (degrees).
        pick_failure_prob: probability that one pick attempt fails.
        seed: seed of the noise and pick-failure generator.
        settle: let released blocks rest on their support.
        collapse: simulate collapses of unstable structures.
        tol: contact tolerance of the true world's stability check (block units).
        angle_tol_deg: angle tolerance of that check (degrees).
        mu: friction coefficient.
    """

    def __init__(
        self,
        noise_xz: float = 0.01,
        noise_theta_deg: float = 0.5,
        bias_xz: tuple[float, float] = (0.0, 0.0),
        bias_theta_deg: float = 0.0,
        pick_failure_prob: float = 0.0,
        seed: int | None = 0,
        settle: bool = True,
        collapse: bool = True,
        tol: float = 0.03,
        angle_tol_deg: float = 3.0,
        mu: float = 0.8,
    ) -> None:
        if noise_xz < 0 or noise_theta_deg < 0:
            raise ValueError(f"noise must be nonnegative, got noise_xz={noise_xz}, noise_theta_deg={noise_theta_deg}")
        if not 0.0 <= pick_failure_prob <= 1.0:
            raise ValueError(f"pick_failure_prob must lie in [0, 1], got {pick_failure_prob}")
        bias = tuple(float(b) for b in bias_xz)
        if len(bias) != 2:
            raise ValueError(f"bias_xz must be (dx, dz), got {bias_xz!r}")
        self.noise_xz = float(noise_xz)
        self.noise_theta_deg = float(noise_theta_deg)
        self.bias_xz = (bias[0], bias[1])
        self.bias_theta_deg = float(bias_theta_deg)
        self.pick_failure_prob = float(pick_failure_prob)
        self._world = World(tol=tol, angle_tol_deg=angle_tol_deg, mu=mu, settle=settle, collapse=collapse)
        self._rng = np.random.default_rng(seed)
        self._held: tuple[str, int] | None = None
        #: The last block as it was released (commanded pose + noise + bias), before settling or collapse.
        self.last_released: Block | None = None

    @property
    def world(self) -> tuple[PlacedBlock, ...]:
        """The true blocks in the cell (ground truth for tests and the synthetic camera)."""
        return self._world.placed

    @property
    def fallen(self) -> tuple[int, ...]:
        """Marker ids that fell in the last placement."""
        return self._world.fallen

    def true_block(self, marker_id: int) -> Block:
        for p in self._world.placed:
            if p.marker_id == marker_id:
                return p.block
        raise KeyError(f"no block with marker id {marker_id} in the world")

    def seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self._world.clear()
        self._held = None
        self.last_released = None

    def pick(self, shape: str, marker_id: int) -> None:
        _check_shape(shape)
        if self._held is not None:
            raise DriverError(f"pick: the gripper already holds a {self._held[0]} (marker {self._held[1]})")
        if self.pick_failure_prob and self._rng.random() < self.pick_failure_prob:
            raise PickError(f"simulated pick failure: no vacuum on the {shape} with marker {marker_id}")
        self._held = (shape, int(marker_id))

    def place(self, pose: Pose, approach: tuple[float, float] | None = None) -> None:
        if self._held is None:
            raise DriverError("place: the gripper holds no block (call pick first)")
        shape, marker_id = self._held
        dx, dz = self._rng.normal(0.0, self.noise_xz, 2) if self.noise_xz else (0.0, 0.0)
        dth = self._rng.normal(0.0, self.noise_theta_deg) if self.noise_theta_deg else 0.0
        released = Block(
            shape,
            Pose(
                pose.x + float(dx) + self.bias_xz[0],
                pose.z + float(dz) + self.bias_xz[1],
                pose.theta + float(dth) + self.bias_theta_deg,
            ),
        )
        self.last_released = released
        self._held = None
        self._world.add(marker_id, released)

    def retreat(self) -> None:
        pass

    def home(self) -> None:
        pass

    def close(self) -> None:
        pass


class DryRunDriver(Driver):
    """Logs every command it would send and moves nothing.

    Commands are kept in :attr:`commands` (dicts with a ``"command"`` key) and logged at
    ``INFO`` through :mod:`logging`. The camera cannot see anything new, so
    :class:`~robot.backend.RobotBackend` reports the commanded pose as observed
    (``moves_blocks = False``); :attr:`world` holds the blocks as commanded, so that a
    :class:`~robot.cameras.SyntheticCamera` can draw what a perfect robot would have built.
    """

    moves_blocks = False

    def __init__(self) -> None:
        self.commands: list[dict[str, object]] = []
        self._placed: list[PlacedBlock] = []
        self._held: tuple[str, int] | None = None

    @property
    def world(self) -> tuple[PlacedBlock, ...]:
        return tuple(self._placed)

    def _log(self, command: str, **args: object) -> None:
        entry: dict[str, object] = {"command": command, **args}
        self.commands.append(entry)
        log.info("dry run: would send %s %s", command, args or "")

    def pick(self, shape: str, marker_id: int) -> None:
        _check_shape(shape)
        self._held = (shape, int(marker_id))
        self._log("pick", shape=shape, marker_id=int(marker_id))

    def place(self, pose: Pose, approach: tuple[float, float] | None = None) -> None:
        self._log("place", x=pose.x, z=pose.z, theta=pose.theta, approach=approach)
        if self._held is not None:
            self._placed.append(PlacedBlock(self._held[1], Block(self._held[0], pose)))
            self._held = None

    def retreat(self) -> None:
        self._log("retreat")

    def home(self) -> None:
        self._log("home")

    def reset(self) -> None:
        self._placed = []
        self._held = None
        self._log("reset")

    def close(self) -> None:
        self._log("close")
