"""Secant correction of the mechanics solver's Gauss-Newton steps.

The Gauss-Newton Hessian ``J^T K J`` leaves out the geometric stiffness of loaded elements (the second
derivative of the strain times the element force).  Where the grid carries large internal moments (stops
pushing against twisted bars) that makes Gauss-Newton converge linearly at a rate near 1 (measured: ~190
iterations on the last activation state of a 10x10 grid, the gradient falling ~2 % per step).
:func:`secant_direction` corrects the Gauss-Newton step with the curvature seen along the last accepted
steps (limited-memory BFGS on top of the factorized Gauss-Newton Hessian as the initial inverse), at the
cost of a few vector products per step: no extra gradient evaluation, no extra factorization.  (Measured
and not kept: conjugate gradients on finite-difference full-Hessian products, preconditioned by the
Gauss-Newton factorization, halved the iterations but cost ~10 gradient evaluations per step.)  Full
solves first try the full Newton step with that geometric stiffness in closed form
(:func:`evocad.simulation.mechanics.solver._geometric`); the secant correction serves the Gauss-Newton
steps, the preview frames' and where the full Hessian is not positive definite.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["secant_direction"]


def secant_direction(g: np.ndarray, precondition: Callable[[np.ndarray], np.ndarray],
                     pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """``-B^-1 g`` with ``B^-1`` the limited-memory BFGS inverse built on ``precondition`` (``H_gn^-1``)
    from the step / gradient-change ``pairs`` (oldest first; pairs with ``s.y <= 0`` are skipped)."""
    use = [(s, y, 1.0 / float(s @ y)) for s, y in pairs if float(s @ y) > 0]
    q = g.copy()
    alphas = []
    for s, y, r in reversed(use):
        a = r * float(s @ q)
        alphas.append(a)
        q -= a * y
    z = precondition(q)
    for (s, y, r), a in zip(use, reversed(alphas)):
        b = r * float(y @ z)
        z += (a - b) * s
    return -z
