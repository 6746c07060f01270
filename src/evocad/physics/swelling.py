"""One swelling model for every primitive (pure numpy; reads only the profile).

The expanding polymer takes up water; evocad models that as a *volumetric* swelling of an incompressible
network (Poisson ratio 0.5, as the paper states), the same in every primitive:

* volume ratio at activation fraction ``f``: ``J(f) = 1 + f (J1 - 1)``;
* ``J1`` is taken from the only swelling figure measured with its geometry, the linear stack's layer
  (0.813 -> 1.245 mm, paper Fig. 1A): a thin layer bonded between rigid disks cannot grow sideways, so
  with an incompressible network its whole volume change goes into its thickness,
  ``J1 = t_wet / t_dry = 1.5314``.  The paper's "up to 200 %" is read as an upper bound (free swelling);
  a profile whose stack implies more than ``swelling_volume_ratio`` is refused;
* free (unconstrained, isotropic) linear swelling strain ``eps(f) = J(f)^(1/3) - 1`` (0.1527 at f = 1):
  what a bilayer's expanding layer would grow by along the strip if nothing held it (Timoshenko's
  mismatch strain);
* modulus of the expanding material ``E(f) = E_dry^(1-f) E_wet^f`` (geometric interpolation between the
  paper's 40 MPa dry and 5 MPa swollen: an assumption; only the two end values are measured).

Consequences (docs/physics.md, "Mechanics"): the linear stack's extension is ``n t_dry (J - 1)`` (the
paper's 0.432 mm per layer exactly); a ring's bilayer bends by Timoshenko's curvature with ``eps``;
a fold joint's free bilayer bends by the same formula, far less than Table 1's stops (the calibrated
drive, see :func:`fold_overdrive`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ProfileError
from ..profile import MechanicsSpec, Profile

__all__ = ["Swelling", "swelling", "timoshenko_curvature", "mechanics_settings", "DEFAULT_FOLD_OVERDRIVE"]

DEFAULT_FOLD_OVERDRIVE = MechanicsSpec.fold_overdrive  # when a profile has no [mechanics] table (assumption, see docs)


def timoshenko_curvature(t1: "float | np.ndarray", t2: "float | np.ndarray", e1: "float | np.ndarray",
                         e2: "float | np.ndarray", de: "float | np.ndarray") -> "float | np.ndarray":
    """Curvature (1/mm) of a free bilayer whose layer 1 (thickness ``t1`` mm, modulus ``e1``) grows by the
    strain ``de`` relative to layer 2 (``t2``, ``e2``) (Timoshenko 1925):
    ``k = 6 de (1+m)^2 / (h [3(1+m)^2 + (1+mn)(m^2 + 1/(mn))])``, ``m = t1/t2``, ``n = e1/e2``."""
    t1 = np.asarray(t1, float)
    t2 = np.asarray(t2, float)
    h = t1 + t2
    m = t1 / t2
    n = np.asarray(e1, float) / np.asarray(e2, float)
    k = 6.0 * np.asarray(de, float) * (1 + m) ** 2 / (h * (3 * (1 + m) ** 2 + (1 + m * n) * (m**2 + 1.0 / (m * n))))
    return float(k) if np.ndim(k) == 0 else k


def mechanics_settings(profile: Profile) -> dict[str, float]:
    """The profile's ``[mechanics]`` settings (validated by the profile reader; defaults when absent).

    ``fold_overdrive`` (>= 0): how far past its stop a calibrated fold joint's natural (stop-free) fold
    lies, as a fraction of its activation fold.  Table 1 shows only that the stops engage; the value is an
    assumption (default 0.10).
    """
    return {"fold_overdrive": float(profile.mechanics.fold_overdrive)}


@dataclass(frozen=True)
class Swelling:
    """The swelling state of a profile's expanding material (units: MPa, mm)."""

    volume_ratio: float  # J1 at full activation
    volume_ratio_bound: float  # the profile's "up to" free swelling volume ratio
    e_dry: float
    e_wet: float
    nu_expanding: float
    e_rigid: float
    nu_rigid: float

    def volume(self, f: "float | np.ndarray") -> "float | np.ndarray":
        """Volume ratio V/V_dry at activation fraction ``f``."""
        return 1.0 + np.asarray(f, float) * (self.volume_ratio - 1.0)

    def free_strain(self, f: "float | np.ndarray" = 1.0) -> "float | np.ndarray":
        """Free isotropic linear swelling strain at ``f``: ``J(f)^(1/3) - 1``."""
        return np.cbrt(self.volume(f)) - 1.0

    def constrained_thickness_ratio(self, f: "float | np.ndarray" = 1.0) -> "float | np.ndarray":
        """Thickness ratio of a laterally constrained layer at ``f`` (all the volume goes into thickness)."""
        return self.volume(f)

    def modulus(self, f: "float | np.ndarray" = 1.0) -> "float | np.ndarray":
        """Young's modulus (MPa) of the expanding material at ``f`` (geometric dry -> wet interpolation)."""
        f = np.asarray(f, float)
        return self.e_dry ** (1.0 - f) * self.e_wet**f

    def bilayer_curvature(self, t_expanding: "float | np.ndarray", t_rigid: "float | np.ndarray",
                          f: "float | np.ndarray" = 1.0) -> "float | np.ndarray":
        """Timoshenko curvature (1/mm) of a free bilayer at activation ``f`` (expanding side convex)."""
        return timoshenko_curvature(t_expanding, t_rigid, self.modulus(f), self.e_rigid, self.free_strain(f))


def swelling(profile: Profile) -> Swelling:
    """The swelling model of ``profile`` (raises :class:`ProfileError` if the stack exceeds the bound)."""
    lin = profile.linear
    j1 = lin.layer_wet / lin.layer_dry
    m = profile.materials["expanding"]
    bound = float(m.swelling_volume_ratio or j1)
    if j1 > bound + 1e-12:
        raise ProfileError(
            f"the linear layer's {lin.layer_dry:g} -> {lin.layer_wet:g} mm implies a volume ratio of {j1:.4g}, "
            f"above materials.expanding.swelling_volume_ratio = {bound:g}", key="linear.layer_thickness_wet_mm",
            source=profile.source)
    r = profile.materials["rigid"]
    return Swelling(j1, bound, m.youngs_modulus, float(m.youngs_modulus_swollen or m.youngs_modulus), m.poisson_ratio,
                    r.youngs_modulus, r.poisson_ratio)
