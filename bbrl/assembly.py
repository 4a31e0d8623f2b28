"""An assembly: the blocks placed so far on a task — the state ``S_t`` of paper §4.1.

``Assembly`` is an immutable value (task + placed blocks) with the questions every layer
asks of a state: which targets are reached, is it valid and stable, which placements are
feasible next. The planners, the environment, the robot loop and the tests all use it, so
there is one definition of each rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bbrl import geometry as geo
from bbrl import stability
from bbrl.geometry import Array, Block
from bbrl.placements import ActionSet, FeasibleSet, feasible_placements, is_valid
from bbrl.tasks import Task


@dataclass(frozen=True)
class Physics:
    """The physical and action-set parameters shared by every state of a run."""

    actions: ActionSet = field(default_factory=ActionSet)
    mu: float = stability.DEFAULT_MU
    #: Geometric tolerance: contact distance, allowed penetration, obstacle clearance.
    tol: float = geo.EXACT_TOL
    #: Largest angle (degrees) between two faces that still counts as flush.
    angle_tol_deg: float = 0.1
    #: Shrink every contact segment by this much at both ends (block units): 0 is the paper's RBE;
    #: > 0 rejects structures on the tipping limit, which fall under the slightest noise.
    contact_inset: float = 0.0


@dataclass(frozen=True)
class Assembly:
    """Placed blocks on a task (in placement order)."""

    task: Task
    blocks: tuple[Block, ...] = ()

    @property
    def polygons(self) -> Array:
        if not self.blocks:
            return np.zeros((0, 4, 2))
        return np.stack([b.polygon for b in self.blocks])

    def __len__(self) -> int:
        return len(self.blocks)

    def add(self, block: Block) -> Assembly:
        return Assembly(self.task, (*self.blocks, block))

    def replace(self, blocks: tuple[Block, ...]) -> Assembly:
        return Assembly(self.task, tuple(blocks))

    def reached(self, tol: float = geo.EXACT_TOL) -> np.ndarray:
        """Per target: whether it lies inside or on the boundary of some placed block."""
        targets = self.task.target_array
        if not self.blocks:
            return np.zeros(len(targets), bool)
        return geo.contains_points(self.polygons, targets, tol).any(0)

    def solved(self, tol: float = geo.EXACT_TOL) -> bool:
        return bool(self.reached(tol).all())

    def is_valid(self, physics: Physics = Physics()) -> bool:
        """Whether every block is valid with respect to the others, the space and the obstacles."""
        polys = self.polygons
        obstacles = self.task.obstacle_polygons
        return all(is_valid(polys[i], np.delete(polys, i, 0), obstacles, physics.tol) for i in range(len(polys)))

    def stability(self, physics: Physics = Physics(), margin: bool = True) -> stability.StabilityResult:
        """Rigid-block equilibrium of the assembly (floor at z = 0)."""
        if not self.blocks:
            return stability.solve(stability.equilibrium_matrices([], physics.mu), margin=margin)
        system = stability.equilibrium_matrices(
            list(self.polygons), physics.mu, tol=physics.tol, angle_tol_deg=physics.angle_tol_deg,
            inset=physics.contact_inset,
        )  # fmt: skip
        return stability.solve(system, margin=margin)

    def feasible(self, physics: Physics = Physics()) -> FeasibleSet:
        """Feasible placements of the next block (paper's ``A(S)``)."""
        return feasible_placements(
            self.polygons,
            self.task.shapes,
            self.task.obstacle_polygons,
            physics.actions,
            physics.mu,
            physics.tol,
            physics.angle_tol_deg,
            physics.contact_inset,
        )
