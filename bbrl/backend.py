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
ends the episode on either, and also checks every non-exact observed assembly itself
(valid and stable under its tolerances).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from bbrl.geometry import Block, Pose
from bbrl.tasks import Task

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

    def seed(self, seed: int | None) -> None:  # noqa: B027 - optional hook
        """Seed any randomness of the backend."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release hardware or files."""


class SimBackend(Backend):
    """Simulated placement: exact by default, or with seeded Gaussian noise on the commanded pose.

    ``noise_xz`` is the standard deviation (block units) added to ``x`` and ``z``,
    ``noise_theta_deg`` the one added to ``theta`` (degrees); ``bias_xz`` a constant offset.
    """

    def __init__(
        self,
        noise_xz: float = 0.0,
        noise_theta_deg: float = 0.0,
        bias_xz: tuple[float, float] = (0.0, 0.0),
        seed: int | None = None,
    ) -> None:
        if noise_xz < 0 or noise_theta_deg < 0:
            raise ValueError(f"noise must be nonnegative, got noise_xz={noise_xz}, noise_theta_deg={noise_theta_deg}")
        self.noise_xz = float(noise_xz)
        self.noise_theta_deg = float(noise_theta_deg)
        self.bias_xz = (float(bias_xz[0]), float(bias_xz[1]))
        self._rng = np.random.default_rng(seed)

    @property
    def exact(self) -> bool:
        return self.noise_xz == 0 and self.noise_theta_deg == 0 and self.bias_xz == (0.0, 0.0)

    def seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def execute(self, task: Task, blocks: tuple[Block, ...], command: Block) -> Execution:
        if self.exact:
            return Execution((*blocks, command), command)
        dx, dz = self._rng.normal(0.0, self.noise_xz, 2) if self.noise_xz else (0.0, 0.0)
        dth = self._rng.normal(0.0, self.noise_theta_deg) if self.noise_theta_deg else 0.0
        p = command.pose
        landed = Block(command.shape, Pose(p.x + dx + self.bias_xz[0], p.z + dz + self.bias_xz[1], p.theta + dth))
        offset = float(np.hypot(landed.pose.x - p.x, landed.pose.z - p.z))
        return Execution((*blocks, landed), landed, info={"offset": offset})
