"""The contact model: one frozen value that says how blocks touch and what counts as stable.

Every stability question in the project (matrix assembly, :class:`~bbrl.stability.StabilityContext`,
the public :func:`~bbrl.stability.check`, the robot's safety checks) takes one
:class:`ContactModel`, built once from the ``env.physics`` config (``conf/physics/*.yaml``):

* ``mu``: Coulomb friction coefficient of every contact.
* ``side_mu``: the friction coefficient of *side* contacts: those whose unit normal has a vertical
  component below ``side_normal_z`` in magnitude (0.05: faces within 3° of vertical). RBE lets
  two blocks placed side by side press on each other
  with any normal force, so friction on a vertical face can carry a block that nothing squeezes
  (a keystone between parallel walls, a block hanging on its neighbour's side); blocks placed
  side by side have no such squeeze, and every rigid-body engine drops them (RBE's known
  pre-compression limitation). ``side_mu = 0`` keeps normal forces there (a block may still
  lean on its neighbour) but no friction. The paper's RBE: ``side_mu = mu``.
* ``side_normal_z``: which contacts are side contacts (above). The same limitation holds on a
  steep slanted face: a block tipping off its support can *open* its contact with the slanted
  face it leans on, so friction there never arises (the README's *The physics gap*). 0.55 makes
  every face steeper than 57° a side contact — in this block set (faces at multiples of 60° and
  90°) every face that is not horizontal.
* ``tol``: contact distance (block units): faces this close (and within ``angle_tol_deg``) touch.
* ``penetration``: how far a block may overlap another block and still be valid (block units);
  ``None``: ``tol``. Read it as :attr:`ContactModel.max_penetration`.
* ``clearance``: the separation a block must keep from an obstacle, and how far it may reach past
  the construction space's bounds (floor included; block units); ``None``: ``tol``. Read it as
  :attr:`ContactModel.min_clearance`. (:func:`~bbrl.stability.check`, which knows no space, refuses
  input that overlaps another block or the floor by more than ``penetration``.)

  The three are one value in simulation (exact states). Observed, noisy states need them apart
  (``conf/env/robot.yaml``): a contact distance large enough to find the faces that a settled block
  rests on (a wedged keystone sits up to ~0.1 block off its commanded pose), a penetration allowance
  for the neighbours that noise pushed together, and an obstacle clearance that does not grow with
  them (a column 0.05 from its obstacle must stay valid).
* ``angle_tol_deg``: the largest angle between two faces that still counts as flush.
* ``inset``: every contact segment is shrunk by this much at both ends (block units). 0 is
  the paper's RBE; > 0 keeps the resultant away from the very edge of a contact.
* ``min_margin``: the structure must also stand under a uniform horizontal acceleration of
  ``± min_margin · g`` (the λ of :func:`~bbrl.stability.margins`). 0 is the paper's RBE,
  which counts a block whose centroid lies exactly over its support's edge as stable; > 0
  excludes such knife edges and the near-zero-energy mechanisms that no real block survives.
  It costs two more NNLS feasibility tests per check (the set of feasible λ is an interval
  containing 0, so testing its two ends decides ``margin >= min_margin``), not an LP.

The field defaults are the paper's plain RBE (``physics=rbe``); the project's default
configuration (``physics=robust``) sets ``min_margin = 0.02`` and ``side_mu = 0`` (``inset``
stays 0) by the measurement in the README ("Robust stability").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from bbrl.geometry import EXACT_TOL, Array

#: Fields that may be None: they then take the value of ``tol``.
_FOLLOW_TOL = ("penetration", "clearance")


@dataclass(frozen=True)
class ContactModel:
    """How blocks touch and what counts as stable (see the module docstring)."""

    mu: float = 0.8
    side_mu: float | None = None  # None: the same as mu (the paper's RBE)
    side_normal_z: float = 0.05  # |normal_z| below this: a side contact (side_mu); 0.05: within 3° of vertical
    tol: float = EXACT_TOL
    angle_tol_deg: float = 0.1
    inset: float = 0.0
    min_margin: float = 0.0
    density: float = 1.0
    penetration: float | None = None  # None: follows tol (also through replace(tol=...))
    clearance: float | None = None  # None: follows tol

    def __post_init__(self) -> None:
        if self.side_mu is None:
            object.__setattr__(self, "side_mu", self.mu)
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in _FOLLOW_TOL:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"ContactModel.{f.name} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
            if value < 0:
                raise ValueError(f"ContactModel.{f.name} must be nonnegative, got {value!r}")
        if self.side_normal_z > 1:
            raise ValueError(f"ContactModel.side_normal_z must lie in [0, 1] (a unit normal's vertical component), "
                             f"got {self.side_normal_z!r}")  # fmt: skip
        if self.density <= 0:
            raise ValueError(f"ContactModel.density must be positive, got {self.density!r}")

    @property
    def max_penetration(self) -> float:
        """Largest overlap with a placed block that still counts as valid."""
        return self.tol if self.penetration is None else self.penetration

    @property
    def min_clearance(self) -> float:
        """Separation a block must keep from an obstacle (also the largest reach past the space's bounds)."""
        return self.tol if self.clearance is None else self.clearance

    @property
    def robust(self) -> bool:
        """Whether the model is stricter than the paper's RBE (an inset, a minimum margin, less side friction)."""
        return self.inset > 0 or self.min_margin > 0 or self.side_mu < self.mu

    def friction(self, normals: Array) -> Array:
        """Friction coefficient of each contact from its unit normal ``(m, 2)``: ``side_mu`` on side contacts."""
        if self.side_mu == self.mu:  # the paper's RBE: one coefficient everywhere
            return np.full(len(normals), self.mu)
        side = np.abs(np.asarray(normals)[:, 1]) < self.side_normal_z
        return np.where(side, self.side_mu, self.mu)

    def replace(self, **changes: float | None) -> ContactModel:
        """A copy with some fields changed (e.g. the plain-RBE view of a robust model).

        ``penetration`` / ``clearance`` left at None keep following ``tol``.
        """
        return ContactModel(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})

    def plain(self) -> ContactModel:
        """The same contacts judged by the paper's RBE (no inset, no minimum margin)."""
        return self.replace(inset=0.0, min_margin=0.0, side_mu=self.mu)
