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
    """The action set and the contact model shared by every state of a run."""

    actions: ActionSet = field(default_factory=ActionSet)
    #: How blocks touch and what counts as stable (:class:`bbrl.stability.ContactModel`).
    contact: stability.ContactModel = field(default_factory=stability.ContactModel)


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

    def reached(self, tol: float = geo.EXACT_TOL) -> np.ndarray:
        """Per target: whether it lies inside or on the boundary of some placed block."""
        targets = self.task.target_array
        if not self.blocks:
            return np.zeros(len(targets), bool)
        return geo.contains_points(self.polygons, targets, tol).any(0)

    def solved(self, tol: float = geo.EXACT_TOL) -> bool:
        return bool(self.reached(tol).all())

    def candidate_ends_and_reach(self, polygons: Array) -> tuple[np.ndarray, np.ndarray]:
        """Per candidate polygon ``(K, v, 2)``: does it surely end the episode; how many missing targets it reaches.

        The env's ``candidate_ends`` and ``candidate_reach``. A candidate ends the episode when it
        reaches every missing target or uses the last block of the budget.
        """
        missing = self.task.target_array[~self.reached()]
        if len(missing) == 0:
            return np.ones(len(polygons), bool), np.zeros(len(polygons), np.int64)
        inside = geo.contains_points(polygons, missing)
        ends = inside.all(1) | (len(self) + 1 >= self.task.max_blocks)
        return ends, inside.sum(1).astype(np.int64)

    def is_valid(self, physics: Physics = Physics()) -> bool:
        """Whether every block is valid with respect to the others, the space and the obstacles."""
        polys = self.polygons
        obstacles = self.task.obstacle_polygons
        pen, clear = physics.contact.max_penetration, physics.contact.min_clearance
        return all(is_valid(polys[i], np.delete(polys, i, 0), obstacles, pen, clear) for i in range(len(polys)))

    def stability(self, physics: Physics = Physics(), margin: bool = True) -> stability.StabilityResult:
        """Rigid-block equilibrium of the assembly (floor at z = 0) under ``physics.contact``."""
        contact = physics.contact
        system = stability.equilibrium_matrices(list(self.polygons) if self.blocks else [], contact)
        return stability.solve(system, margin=margin, min_margin=contact.min_margin)

    def feasible(self, physics: Physics = Physics()) -> FeasibleSet:
        """Feasible placements of the next block (paper's ``A(S)``)."""
        return feasible_placements(
            self.polygons,
            self.task.shapes,
            self.task.obstacle_polygons,
            physics.actions,
            physics.contact,
        )
