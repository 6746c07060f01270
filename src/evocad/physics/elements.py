"""Element stiffnesses from printed geometry and moduli (pure numpy; mm, MPa = N/mm^2, N mm, rad).

Every primitive joins two rigid bodies; its elastic response is lumped at a *mid frame* (the middle of its
compliant part) as six compliances, in the order ``(rot x, rot y, rot z, trans x, trans y, trans z)`` of
that frame: x along the element, y across it (for a fold strip: its width, the hinge axis), z through its
thickness.  For a straight uniform segment of length ``L`` measured at its midpoint these are exact
(Euler-Bernoulli + Timoshenko shear):

    rot:   L/GJ, L/EI_y, L/EI_z        trans:  L/EA,  L/(k GA) + L^3/(12 EI_z),  L/(k GA) + L^3/(12 EI_y)

(the end-to-end rotation/translation coupling of a cantilever vanishes at the midpoint).  Sections:

* :class:`LayeredStrip` - a rectangular strip of bonded layers (the fold joint's bilayer hinge, a ring
  wall): modulus-weighted neutral axis for bending, ``GJ = 4 w sum G_i int (z - z_g)^2 dz (1 - 0.63 t/w)``
  (St Venant's thin-strip torsion ``J = w t^3/3 (1 - 0.63 t/w)`` generalised to layers by their shear
  moduli), shear factor 5/6;
* circular disks in series (the linear stack), the expanding layers with Gent's bonded-layer moduli
  (compression ``E (1 + 2 S^2)``, bending ``E (1 + 2 S^2 / 3)``, shape factor ``S = D / 4t``);
* the ring: two pinned bilayer half rings, axial compliance of a pinned circular arc
  ``int y^2 ds / EI + S / EA`` (elastica, small load), the other directions as two walls in parallel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["LayeredStrip", "segment_compliance", "torsion_constant_thin", "torsion_constant_exact",
           "stack_compliance", "arc_chord", "arc_axial_compliance", "SHEAR_FACTOR"]

SHEAR_FACTOR = 5.0 / 6.0


def _shear_modulus(e: "float | np.ndarray", nu: "float | np.ndarray") -> "float | np.ndarray":
    return np.asarray(e, float) / (2.0 * (1.0 + np.asarray(nu, float)))


def torsion_constant_thin(w: "float | np.ndarray", t: "float | np.ndarray") -> "float | np.ndarray":
    """St Venant torsion constant (mm^4) of a thin rectangle ``w x t`` (t <= w): ``w t^3/3 (1 - 0.63 t/w)``."""
    w = np.asarray(w, float)
    t = np.asarray(t, float)
    a, b = np.maximum(w, t), np.minimum(w, t)
    return a * b**3 / 3.0 * (1.0 - 0.63 * b / a)


def torsion_constant_exact(w: float, t: float, terms: int = 200) -> float:
    """St Venant's series for a solid ``w x t`` rectangle (mm^4), the reference for the thin-strip formula:
    ``J = a b^3 [1/3 - (64/pi^5)(b/a) sum_{n odd} tanh(n pi a / 2b) / n^5]``, ``a >= b``."""
    a, b = max(w, t), min(w, t)
    n = np.arange(1, 2 * terms, 2, dtype=float)
    s = float(np.sum(np.tanh(n * math.pi * a / (2 * b)) / n**5))
    return a * b**3 * (1.0 / 3.0 - 64.0 / math.pi**5 * (b / a) * s)


@dataclass(frozen=True)
class LayeredStrip:
    """A strip of width ``width`` (mm) made of bonded layers ``(z0, z1, E, nu)`` stacked in z (mm, MPa).

    Arrays broadcast, so one object can describe many strips at once.
    """

    width: "float | np.ndarray"
    layers: Sequence[tuple]

    def _sum(self, fn) -> np.ndarray:
        return sum(fn(np.asarray(z0, float), np.asarray(z1, float), np.asarray(e, float), np.asarray(nu, float))
                   for z0, z1, e, nu in self.layers)

    @property
    def thickness(self) -> np.ndarray:
        return self._sum(lambda z0, z1, e, nu: z1 - z0)

    @property
    def ea(self) -> np.ndarray:
        """Axial stiffness (N)."""
        return self.width * self._sum(lambda z0, z1, e, nu: e * (z1 - z0))

    def _centroid(self, weight) -> np.ndarray:
        num = self._sum(lambda z0, z1, e, nu: weight(e, nu) * (z1 - z0) * (z0 + z1) / 2)
        den = self._sum(lambda z0, z1, e, nu: weight(e, nu) * (z1 - z0))
        return num / den

    def _second_moment(self, weight) -> np.ndarray:
        zc = self._centroid(weight)
        return self._sum(lambda z0, z1, e, nu: weight(e, nu) * ((z1 - zc) ** 3 - (z0 - zc) ** 3) / 3.0)

    @property
    def neutral_axis(self) -> np.ndarray:
        """z (mm) of the modulus-weighted centroid."""
        return self._centroid(lambda e, nu: e)

    @property
    def ei_y(self) -> np.ndarray:
        """Bending stiffness about the width axis (N mm^2): the hinge bending of a fold strip."""
        return self.width * self._second_moment(lambda e, nu: e)

    @property
    def ei_z(self) -> np.ndarray:
        """Bending stiffness about the thickness axis (N mm^2): in-plane (lateral) bending."""
        return self._sum(lambda z0, z1, e, nu: e * (z1 - z0)) * self.width**3 / 12.0

    @property
    def gj(self) -> np.ndarray:
        """St Venant torsion stiffness (N mm^2) of the thin layered strip (see the module docs)."""
        t = self.thickness
        w = np.asarray(self.width, float)
        corr = 1.0 - 0.63 * np.minimum(t, w) / np.maximum(t, w)
        return 4.0 * w * self._second_moment(_shear_modulus) * corr

    def eigen_curvature(self, strains: Sequence) -> np.ndarray:
        """Curvature (1/mm, about the width axis) a free strip takes when layer ``i`` grows by the free
        strain ``strains[i]``: the eigen-moment ``w sum E_i eps_i int (z - z_n) dz`` over ``EI_y`` (the
        axial force it also causes only stretches the strip about its neutral axis)."""
        zn = self.neutral_axis
        m = sum(np.asarray(e, float) * np.asarray(eps, float) * ((z1 - zn) ** 2 - (z0 - zn) ** 2) / 2
                for (z0, z1, e, _), eps in zip(self.layers, strains))
        return self.width * m / self.ei_y

    @property
    def ga(self) -> np.ndarray:
        """Shear stiffness k G A (N), k = 5/6."""
        return SHEAR_FACTOR * self.width * self._sum(lambda z0, z1, e, nu: _shear_modulus(e, nu) * (z1 - z0))


def segment_compliance(length: "float | np.ndarray", ea, ei_y, ei_z, gj, ga_y, ga_z) -> np.ndarray:
    """(..., 6) compliances of a straight uniform segment at its midpoint (rad/(N mm), mm/N)."""
    L = np.asarray(length, float)
    return np.stack(np.broadcast_arrays(
        L / gj, L / ei_y, L / ei_z, L / ea, L / ga_y + L**3 / (12.0 * ei_z), L / ga_z + L**3 / (12.0 * ei_y)), -1)


def stack_compliance(layers, t_layer, t_rigid, diameter, e_exp, nu_exp, e_rigid, nu_rigid) -> np.ndarray:
    """(..., 6) compliances at mid length of a linear stack: ``layers`` expanding layers (thickness
    ``t_layer``) and ``layers + 1`` rigid disks (``t_rigid``), diameter ``diameter`` (mm), in series.

    The expanding layers are bonded to the disks: Gent's moduli with shape factor ``S = D / 4t``
    (compression/tension ``E (1 + 2 S^2)``, bending ``E (1 + 2 S^2/3)``)."""
    n = np.asarray(layers, float)
    D = np.asarray(diameter, float)
    area = math.pi * D**2 / 4
    inertia = math.pi * D**4 / 64
    polar = 2 * inertia
    S = D / (4.0 * np.asarray(t_layer, float))
    e_c = e_exp * (1 + 2 * S**2)
    e_b = e_exp * (1 + 2 * S**2 / 3)
    g_e, g_r = _shear_modulus(e_exp, nu_exp), _shear_modulus(e_rigid, nu_rigid)
    le, lr = n * t_layer, (n + 1) * t_rigid
    length = le + lr
    ei = length / (le / (e_b * inertia) + lr / (e_rigid * inertia))
    c_rot = [le / (g_e * polar) + lr / (g_r * polar), le / (e_b * inertia) + lr / (e_rigid * inertia)]
    c_shear = le / (SHEAR_FACTOR * g_e * area) + lr / (SHEAR_FACTOR * g_r * area) + length**3 / (12 * ei)
    out = np.stack(np.broadcast_arrays(c_rot[0], c_rot[1], c_rot[1], le / (e_c * area) + lr / (e_rigid * area),
                                       c_shear, c_shear), -1)
    return out


def arc_chord(curvature: "float | np.ndarray", length: "float | np.ndarray") -> np.ndarray:
    """Chord (mm) of a circular arc of ``length`` and signed ``curvature`` (1/mm): ``2 sin(k s/2) / k``."""
    k = np.asarray(curvature, float)
    s = np.asarray(length, float)
    x = k * s / 2
    small = np.abs(x) < 1e-8
    return np.where(small, s * (1 - x**2 / 6), 2 * np.sin(np.where(small, 1.0, x)) / np.where(small, 1.0, k))


def arc_axial_compliance(curvature, length, ei, ea) -> np.ndarray:
    """Chord-direction compliance (mm/N) of a pin-ended circular arc under a small chord force:
    ``int y^2 ds / EI + s / EA`` with ``y`` the distance to the chord,
    ``int y^2 ds = rho^3 [a/2 + a cos^2(a/2) - 3/2 sin a]`` (``a = k s``, ``rho = 1/k``)."""
    k = np.abs(np.asarray(curvature, float))
    s = np.asarray(length, float)
    a = k * s
    small = a < 0.05
    ks = np.where(small, 1.0, k)
    aa = np.where(small, 1.0, a)
    big = (aa + aa * np.cos(aa) / 2 - 1.5 * np.sin(aa)) / ks**3
    series = k**2 * s**5 / 120.0 - k**4 * s**7 / 2520.0  # the same integral's series as a -> 0
    return np.where(small, series, big) / ei + s / ea
