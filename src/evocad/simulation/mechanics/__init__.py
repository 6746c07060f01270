"""The mechanics model: equilibrium of a layout's rigid bodies held by elastic primitives.

:func:`equilibrium` solves one activation state (minimum total elastic energy, stops as unilateral
contacts); :func:`simulate_mechanics` follows the activation over time (warm starts along the path) and
returns a :class:`~evocad.simulate.trajectory.Trajectory`.  Model and formulas: docs/physics.md,
"Mechanics".  Units: mm, degrees (reports), N, N mm (energies in N mm = mJ), minutes.
"""

from __future__ import annotations

from .equilibrium import Equilibrium, equilibrium, simulate_mechanics
from .model import MechanicsModel

__all__ = ["equilibrium", "simulate_mechanics", "Equilibrium", "MechanicsModel"]
