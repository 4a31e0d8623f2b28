"""The backend seam: whatever places the blocks (a simulator or a robot cell) and reports the result.

The environment (:mod:`bbrl.env`) decides *which* placement to make; a :class:`Backend`
makes it and reports the assembly as it really is afterwards — in simulation the
commanded block (optionally with placement noise), on a robot the blocks the camera
detected. The environment then goes on from the observed state (dm_control's
physics/task split: the backend is the physics, the task scores and terminates).

A backend never decides success; it reports. ``Execution.status`` says whether the
placement happened (``"placed"``) or could not be carried out (``"aborted"``, e.g. a robot
that failed to pick a block after its retries); ``Execution.collapsed`` that the backend
saw the structure fail (a robot cell notices a placed block that moved). The environment
ends the episode on either. Whether the structure stands is the backend's word (the
rigid-body engine in :class:`SimBackend`, the robot's collapse detection); the environment
itself checks only the task's rules on an observed assembly (inside the space, out of the
obstacles).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from bbrl.geometry import Block, Pose
from bbrl.tasks import Task
from bbrl.world import DEFAULT_SETTINGS, EngineSettings, World

PLACED, ABORTED = "placed", "aborted"


@dataclass(frozen=True)
class Execution:
    """What a backend reports after one placement."""

    blocks: tuple[Block, ...]  # the whole observed assembly after the step, in placement order
    executed: Block | None  # the new block as it landed (None if nothing was placed)
    status: str = PLACED  # PLACED or ABORTED
    info: dict[str, object] = field(default_factory=dict)  # backend-specific: timings, residuals, flags
    #: The backend saw the structure fail (e.g. a placed block moved): the env ends the episode as a collapse.
    collapsed: bool = False


class Backend(abc.ABC):
    """Places blocks and observes the assembly. Implementations: :class:`SimBackend`, ``robot.RobotBackend``."""

    def reset(self, task: Task) -> tuple[Block, ...]:
        """Start an episode on ``task``; return the observed initial assembly (normally empty)."""
        return ()

    @abc.abstractmethod
    def execute(self, task: Task, blocks: tuple[Block, ...], command: Block) -> Execution:
        """Place ``command`` on top of the current (observed) assembly ``blocks``."""

    def admissible(self, task: Task, blocks: tuple[Block, ...], candidates: tuple[Block, ...]) -> np.ndarray | None:
        """Which of the feasible ``candidates`` this backend can carry out from ``blocks`` (``None``: all).

        Called by the env before the policy chooses, so that a placement the backend could not make
        (a robot whose gripper would hit the structure on the way down) is never offered: it is
        removed from the action set, not aborted after the choice. Returns a boolean mask, one entry
        per candidate.
        """
        return None

    @property
    def exact(self) -> bool:
        """Whether a placement lands exactly where it was commanded (a deterministic world); not known: False."""
        return False

    def seed(self, seed: int | None) -> None:  # noqa: B027 - optional hook
        """Seed any randomness of the backend."""

    def state_dict(self) -> dict[str, object]:
        """What a checkpoint needs to continue the backend's randomness (empty: nothing to restore)."""
        return {}

    def load_state_dict(self, state: dict[str, object]) -> None:  # noqa: B027 - optional hook
        """Restore :meth:`state_dict`."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release hardware or files."""


def _noise_error(noise_xz: float, noise_theta_deg: float) -> None:
    if noise_xz < 0 or noise_theta_deg < 0:
        raise ValueError(f"noise must be nonnegative, got noise_xz={noise_xz}, noise_theta_deg={noise_theta_deg}")


@dataclass(frozen=True)
class PlacementNoise:
    """Seeded Gaussian placement error: ``x``, ``z`` (block units) and ``theta`` (degrees), plus a bias.

    The one noise model of the project: the simulated backend and the robot's simulated cell
    (``robot.drivers.SimDriver``) both draw from it.
    """

    xz: float = 0.0
    theta_deg: float = 0.0
    bias_xz: tuple[float, float] = (0.0, 0.0)
    bias_theta_deg: float = 0.0

    def __post_init__(self) -> None:
        _noise_error(self.xz, self.theta_deg)
        bias = tuple(float(b) for b in self.bias_xz)
        if len(bias) != 2:
            raise ValueError(f"bias_xz must be (dx, dz), got {self.bias_xz!r}")
        object.__setattr__(self, "bias_xz", bias)

    @property
    def exact(self) -> bool:
        return self.xz == 0 and self.theta_deg == 0 and self.bias_xz == (0.0, 0.0) and self.bias_theta_deg == 0

    def apply(self, block: Block, rng: np.random.Generator) -> Block:
        """``block`` displaced by one draw (draws nothing for a zero standard deviation)."""
        dx, dz = rng.normal(0.0, self.xz, 2) if self.xz else (0.0, 0.0)
        dth = rng.normal(0.0, self.theta_deg) if self.theta_deg else 0.0
        p = block.pose
        return Block(block.shape, Pose(p.x + float(dx) + self.bias_xz[0], p.z + float(dz) + self.bias_xz[1],
                                       p.theta + float(dth) + self.bias_theta_deg))  # fmt: skip


class SimBackend(Backend):
    """Simulated placement: exact, or noisy placements settled by the rigid-body engine.

    ``noise_xz`` is the standard deviation (block units) added to ``x`` and ``z``,
    ``noise_theta_deg`` the one added to ``theta`` (degrees); ``bias_xz`` a constant offset.
    A noisy placement is released into a :class:`bbrl.world.World` (``engine`` settings:
    release protocol, settle time, fall tolerances) and the observed assembly is the settled
    one; the engine judges a collapse (a placed block moved more than ``engine.move_tol`` or
    turned more than ``engine.turn_tol_deg``, or the engine failed), never a re-run of RBE.
    An exact backend places the commanded block as it is and skips the engine unless
    ``settle_exact``: the feasible set's robust RBE then stands in for the engine. It does not
    guarantee that the structure stands — some structures it accepts fall in the engine (a
    learned policy finds them: the README's *Reproduction* counts them, ``stands`` in
    ``records.csv``); ``settle_exact=true`` makes the engine judge every placement, and a fall
    ends the episode as a collapse.
    """

    def __init__(
        self,
        noise_xz: float = 0.0,
        noise_theta_deg: float = 0.0,
        bias_xz: tuple[float, float] = (0.0, 0.0),
        seed: int | None = None,
        engine: EngineSettings | None = None,
        settle_exact: bool = False,
    ) -> None:
        self.noise = PlacementNoise(float(noise_xz), float(noise_theta_deg), tuple(bias_xz))
        self.engine = DEFAULT_SETTINGS if engine is None else engine
        self.settle_exact = bool(settle_exact)
        self._rng = np.random.default_rng(seed)
        self._world: World | None = None

    @property
    def exact(self) -> bool:
        return self.noise.exact

    def seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def state_dict(self) -> dict[str, object]:
        return {"rng": self._rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, object]) -> None:
        self._rng.bit_generator.state = state["rng"]

    def reset(self, task: Task) -> tuple[Block, ...]:
        self._world = World(self.engine, statics=list(task.obstacle_polygons))
        return ()

    def execute(self, task: Task, blocks: tuple[Block, ...], command: Block) -> Execution:
        if self.exact and not self.settle_exact:
            return Execution((*blocks, command), command)
        noisy = self.noise.apply(command, self._rng)
        if self._world is None:
            self._world = World(self.engine, statics=list(task.obstacle_polygons))
        if self._world.blocks != tuple(blocks):
            self._world.reset(blocks)
        st = self._world.place(command, noisy)
        landed = st.blocks[-1]
        info: dict[str, object] = {
            "offset": float(np.hypot(landed.pose.x - command.pose.x, landed.pose.z - command.pose.z)),
            "engine_s": st.sim_time_s,
            "engine_steps": st.steps,
        }
        if st.collapsed:
            info["collapse_reason"] = st.reason or f"blocks {list(st.fallen)} fell"
        return Execution(st.blocks, landed, info=info, collapsed=st.collapsed)
