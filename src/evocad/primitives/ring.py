"""The ring stretching primitive (paper Fig. 1B): a bilayer ring that swells open into a bar.

Geometry (prototype frame, along +X): a ring in the XY plane, centred at ``x = R + h/2``, whose wall is a
bilayer of total radial thickness ``h = t_expanding + t_rigid`` around the centre-line radius ``R``: the
expanding layer inside, the rigid layer outside.  Two short rigid tabs (bar diameter) join the ring to the
bars at ``x = 0`` and ``x = printed_length``; the ring is as tall (Z) as a bar is thick.

Activation (paper): "half of its circumference becomes the deformed length".  Each half ring (centre-line
length ``pi R``) straightens, so the primitive grows from ``2R + h`` to ``pi R + h``: an extension of
``(pi - 2) R``.

Sizing (Timoshenko 1925): straightening a ring of radius ``R`` takes a swelling-induced curvature change of
``1/R``; the swelling strain is the one swelling model's free strain (:mod:`evocad.physics.swelling`).  evocad searches the printable layer thicknesses (multiples of the XY voxel between the
profile's ``ring.min_layer_mm`` and ``ring.max_layer_mm``) for the bilayer whose free curvature ``k`` is
at least ``1/R`` with the smallest overshoot (``k R`` just above 1), and refuses rings no printable
bilayer can open (:class:`RingCannotOpenError`, which names the smallest ring that opens).

Partial rings (``partial=True``, :meth:`RingStretch.partial_for_extension`): a ring smaller than the
smallest one that opens fully, whose bilayer relieves only part of its curvature.  Each half ring
(length ``S = pi R``) then settles at the uniform curvature ``k = 1/R - kappa`` (``kappa`` the bilayer's
Timoshenko curvature, ``kappa R < 1``) and the primitive spans the arc's chord plus the wall::

    extension e = 2 sin(k S / 2) / k - 2 R          (-> (pi - 2) R as kappa R -> 1)

This fills the stretch range between the largest linear stack a short bar section holds and the
smallest full ring (3.77 mm, 7.1 mm long with the bundled profile).  Only rings that relieve at least
``MIN_PARTIAL_OPENING`` of their curvature (``kappa R >= 0.75``) are made: the necks' resistance, which the
free-bilayer claim leaves out, then costs less than 5 % of the extension in the mechanics model
(tests/test_mechanics.py), and the extension depends less on the swelling (the tolerance analysis varies
it).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from ..errors import ParameterError, RingCannotOpenError
from ..geometry import check_solid, cut, x_box, z_cylinder
from ..model import Body
from ..physics.swelling import swelling, timoshenko_curvature
from ..profile import Profile
from ._base import StretchPrimitive, positive, printable, resolve_profile
from .params import RingParams

__all__ = ["RingStretch"]

#: largest ring centre-line radius (mm): the ring must fit a printer tray (Stratasys Connex 500: 490 x 390 mm)
MAX_RADIUS_MM = 195.0
MAX_EXTENSION_MM = (math.pi - 2) * MAX_RADIUS_MM


@lru_cache(maxsize=64)
def _layer_grid(profile_id: int, lo: float, hi: float, res: float) -> np.ndarray:
    n0 = max(1, math.ceil(lo / res - 1e-9))
    n1 = max(n0, math.floor(hi / res + 1e-9))
    return np.arange(n0, n1 + 1) * res


def bilayer_curvature(profile: Profile, t_expanding: "float | np.ndarray", t_rigid: "float | np.ndarray") -> "float | np.ndarray":
    """Curvature change (1/mm) of the ring's swollen bilayer: Timoshenko's formula with the swelling model's
    free strain and the modulus ``ring.expanding_modulus`` names."""
    sw = swelling(profile)
    e = sw.e_wet if profile.ring.expanding_modulus == "swollen" else sw.e_dry
    return timoshenko_curvature(t_expanding, t_rigid, e, sw.e_rigid, sw.free_strain(1.0))


NECK_LENGTH_VOXELS = 12  # ~1.0 mm: neck length between tab and half ring
NECK_WIDTH_VOXELS = 3  # ~0.25 mm: neck width (in the ring plane)
MIN_PARTIAL_OPENING = 0.75  # a partial ring relieves at least this fraction of its curvature (kappa R)


class RingStretch(StretchPrimitive):
    """A bilayer ring of centre-line radius ``radius`` (mm).  Prefer :meth:`for_extension`."""

    kind = "ring"

    def __init__(
        self,
        radius: float,
        t_expanding: float | None = None,
        t_rigid: float | None = None,
        height: float | None = None,
        profile: "Profile | str | None" = None,
        partial: bool = False,
    ):
        self.profile = p = resolve_profile(profile)
        if not isinstance(partial, bool):
            raise ParameterError("partial", partial, "must be True or False (a ring that opens only partly)")
        self.partial = partial
        self.radius = printable("radius", radius, p)
        self.height = printable("height", p.bar.diameter if height is None else height, p)
        if self.height < p.bar.diameter - 1e-12:
            raise ParameterError("height", self.height, f"must be >= the bar diameter ({p.bar.diameter:g} mm)")
        if t_expanding is None or t_rigid is None:
            te, tr = self.size_layers(self.radius, p)
            t_expanding = te if t_expanding is None else t_expanding
            t_rigid = tr if t_rigid is None else t_rigid
        self.t_expanding = printable("t_expanding", t_expanding, p, p.ring.min_layer)
        self.t_rigid = printable("t_rigid", t_rigid, p, p.ring.min_layer)
        h = self.t_expanding + self.t_rigid
        if self.radius - h / 2 < p.bar.diameter / 2:
            raise ParameterError(
                "radius", self.radius,
                f"must leave an inner radius of at least half a bar diameter: radius >= {h / 2 + p.bar.diameter / 2:.4g} mm "
                f"for these layers",
            )
        if partial:
            length, _ = self.neck
            if self.radius - h / 2 <= p.bar.diameter / 2 + length + p.resolution:
                raise ParameterError("radius", self.radius, f"a partial ring's inner wall must clear its necks: radius > "
                                     f"{h / 2 + p.bar.diameter / 2 + length + p.resolution:.4g} mm for these layers")
            if self.opening_ratio >= 1.0:
                raise ParameterError("partial", partial, f"this ring opens fully (kappa R = {self.opening_ratio:.3g}): "
                                     "use partial=False")
            if self.opening_ratio < MIN_PARTIAL_OPENING:
                raise RingCannotOpenError("radius", self.radius, f"these layers relieve only {self.opening_ratio:.0%} of "
                                          f"the ring's curvature; a partial ring needs >= {MIN_PARTIAL_OPENING:.0%}")
        elif self.opening_ratio < 1.0 - 1e-12:
            raise RingCannotOpenError(
                "radius", self.radius,
                f"these layers (expanding {self.t_expanding:.4g} mm, rigid {self.t_rigid:.4g} mm) bend only to "
                f"{self.curvature:.4g}/mm but opening needs 1/R = {1 / self.radius:.4g}/mm",
            )
        self._freeze()

    # ---- sizing --------------------------------------------------------------------------------------

    @staticmethod
    def size_layers(radius: float, profile: Profile) -> tuple[float, float]:
        """Printable (t_expanding, t_rigid) whose Timoshenko curvature opens a ring of ``radius``.

        Raises :class:`RingCannotOpenError` if none can.
        """
        p = profile
        grid = _layer_grid(id(p), p.ring.min_layer, p.ring.max_layer, p.printer.xy_resolution)
        te, tr = np.meshgrid(grid, grid, indexing="ij")
        k = np.asarray(bilayer_curvature(p, te, tr))
        fits = (te + tr) / 2 + p.bar.diameter / 2 <= radius
        ok = (k * radius >= 1.0) & fits
        if not ok.any():
            r_min = RingStretch.min_radius(p)
            raise RingCannotOpenError(
                "radius", radius,
                f"no printable bilayer opens a ring this small (profile {p.name!r}): radius must be >= {r_min:.4g} mm, "
                f"i.e. an extension >= {(math.pi - 2) * r_min:.4g} mm",
            )
        over = np.where(ok, k * radius - 1.0, np.inf)
        best = over.min()
        # among near-equal overshoots, prefer the thicker rigid layer (stiffer ring)
        cand = np.argwhere(over <= best + 1e-6)
        i, j = max(cand, key=lambda ij: (tr[tuple(ij)], -te[tuple(ij)]))
        return float(te[i, j]), float(tr[i, j])

    @staticmethod
    def min_radius(profile: Profile) -> float:
        """Smallest centre-line radius (mm) a printable bilayer can open."""
        p = profile
        grid = _layer_grid(id(p), p.ring.min_layer, p.ring.max_layer, p.printer.xy_resolution)
        te, tr = np.meshgrid(grid, grid, indexing="ij")
        k = np.asarray(bilayer_curvature(p, te, tr))
        # need k >= 1/R and R >= h/2 + bar/2
        r_needed = np.maximum(1.0 / k, (te + tr) / 2 + p.bar.diameter / 2)
        return float(r_needed.min())

    @classmethod
    def for_extension(cls, mm: float, profile: "Profile | str | None" = None) -> "RingStretch":
        """The ring that lengthens by ``mm`` (``(pi - 2) R``, ring diameter on the printer grid)."""
        p = resolve_profile(profile)
        e = positive("extension", mm)
        if e > MAX_EXTENSION_MM:
            raise ParameterError("extension", e, f"must be <= {MAX_EXTENSION_MM:g} mm: a ring for it would be "
                                 f"{2 * e / (math.pi - 2):.4g} mm across, more than a printer tray "
                                 f"({2 * MAX_RADIUS_MM:g} mm); use several rings or linear stacks")
        r = e / (math.pi - 2)
        diameter = p.printer.snap(2 * r, "nearest")
        r_q = max(diameter, p.resolution) / 2
        r_min = cls.min_radius(p)
        if r_q < r_min - 1e-12 and r >= r_min - 1e-9:
            # asked for (at least) the smallest ring: the nearest grid diameter fell just below it
            r_q = p.printer.snap(2 * r_min, "up") / 2
        if r_q < r_min - 1e-12:
            raise RingCannotOpenError(
                "extension", e,
                f"rings extend by at least {(math.pi - 2) * r_min:.4g} mm with profile {p.name!r} "
                f"(smaller rings cannot swell open)",
                "use LinearStretch for small extensions",
            )
        return cls(r_q, profile=p)

    @classmethod
    def partial_for_extension(cls, mm: float, profile: "Profile | str | None" = None, *,
                              max_length: float | None = None, max_outer_radius: float | None = None,
                              tolerance: float | None = None) -> "RingStretch":
        """The partial ring (see the module docs) that extends by ``mm`` within ``tolerance`` (default half
        a linear layer step), no longer than ``max_length`` and no wider than ``max_outer_radius`` (mm).

        Among the rings on the printer grid (diameter and layers in whole XY voxels, ``kappa R`` from
        ``MIN_PARTIAL_OPENING`` to 1) within the tolerance: the nearest extension, then the one that opens
        furthest (the least sensitive to the swelling).  Raises :class:`RingCannotOpenError` when none fits.
        """
        p = resolve_profile(profile)
        e = positive("extension", mm)
        tol = p.linear.step / 2 if tolerance is None else positive("tolerance", tolerance)
        best = _partial_search(p, e, tol, math.inf if max_length is None else positive("max_length", max_length),
                               math.inf if max_outer_radius is None else positive("max_outer_radius", max_outer_radius))
        if best is None:
            raise RingCannotOpenError("extension", e, f"no partial ring of profile {p.name!r} extends by it within "
                                      f"{tol:.3g} mm in {max_length} mm of bar", "use LinearStretch or a full RingStretch")
        r, te, tr = best
        return cls(r, te, tr, profile=p, partial=True)

    # ---- predictions ---------------------------------------------------------------------------------

    @property
    def thickness(self) -> float:
        """Radial wall thickness h (mm)."""
        return self.t_expanding + self.t_rigid

    @property
    def curvature(self) -> float:
        """Free curvature change of the swollen bilayer (1/mm, Timoshenko)."""
        return float(bilayer_curvature(self.profile, self.t_expanding, self.t_rigid))

    @property
    def opening_ratio(self) -> float:
        """``k R``: 1 means the swelling exactly straightens each half ring; above 1 there is reserve."""
        return self.curvature * self.radius

    @property
    def printed_length(self) -> float:
        """Span as printed (mm): the ring's outer diameter ``2R + h``."""
        return 2 * self.radius + self.thickness

    @property
    def activated_length(self) -> float:
        """Span after activation (mm): half the centre-line circumference plus the wall, ``pi R + h``; for
        a partial ring the chord of its relieved half ring plus the wall."""
        if self.partial:
            return float(partial_chord(self.radius, self.curvature)) + self.thickness
        return math.pi * self.radius + self.thickness

    @property
    def extension(self) -> float:
        """Lengthening on activation (mm): ``(pi - 2) R``; a partial ring's from its chord."""
        return self.activated_length - self.printed_length

    @property
    def name(self) -> str:
        return f"ring_R{self.radius:.4f}"

    # ---- geometry ------------------------------------------------------------------------------------

    def _key(self):
        return (round(self.radius, 9), round(self.t_expanding, 9), round(self.t_rigid, 9), round(self.height, 9),
                self.partial)

    @property
    def neck(self) -> tuple[float, float]:
        """(length, width) in mm of the four compliant necks that pin the half rings to the tabs."""
        res = self.profile.printer.xy_resolution
        return NECK_LENGTH_VOXELS * res, min(NECK_WIDTH_VOXELS * res, self.thickness)

    def _build(self) -> list[Body]:
        """Two tabs, two half-ring bilayer walls (rigid outside, expanding inside) and four expanding necks.

        Pin-like ends (mechanics, docs/physics.md "Mechanics"): a half ring clamped at both ends cannot
        open by a uniform change of natural curvature, so the wall is cut away within ``|y| < y_cut`` of
        both ends and each half ring hangs from its tab by a slender neck of expanding material
        (``NECK_WIDTH_VOXELS`` wide, ``NECK_LENGTH_VOXELS`` long, ring-high), whose bending stiffness is
        a few per cent of the half ring's ``2 EI / (pi R)``: the ends turn freely through the 90 degrees
        each half ring needs to straighten.
        """
        p = self.profile
        h = self.thickness
        r_in = self.radius - h / 2
        r_mid = r_in + self.t_expanding
        r_out = self.radius + h / 2
        xc = r_out
        z0, z1 = -self.height / 2, self.height / 2
        rb = p.bar.diameter / 2
        length, width = self.neck
        y_cut = rb + length
        x_o = r_out - math.sqrt(r_out**2 - y_cut**2)  # outer face of the wall at the cut
        x_tab = x_o + width

        def annulus(a: float, b: float):
            return cut(z_cylinder(b, z0, z1, (xc, 0.0)), [z_cylinder(a, z0 - 1, z1 + 1, (xc, 0.0))])

        slots = [x_box(-1.0, r_out, -y_cut, y_cut, z0 - 1, z1 + 1), x_box(r_out, 2 * r_out + 1.0, -y_cut, y_cut, z0 - 1, z1 + 1)]
        upper = x_box(-1.0, 2 * r_out + 1.0, 0.0, r_out + 1.0, z0 - 1, z1 + 1)
        lower = x_box(-1.0, 2 * r_out + 1.0, -r_out - 1.0, 0.0, z0 - 1, z1 + 1)
        bodies = []
        for nm, mat, (a, b) in (("rigid", "rigid", (r_mid, r_out)), ("expanding", "expanding", (r_in, r_mid))):
            wall = annulus(a, b)
            for side, other in (("upper", lower), ("lower", upper)):
                half = check_solid(cut(wall, slots + [other]), f"ring {nm} {side} half")
                bodies.append(Body(f"ring_{nm}_{side}", mat, half))
        for end, (xa, xb) in (("a", (0.0, x_tab)), ("b", (2 * r_out - x_tab, 2 * r_out))):
            bodies.append(Body(f"tab_{end}", "rigid", check_solid(x_box(xa, xb, -rb, rb, z0, z1), "ring tab")))
            n0, n1 = (x_o, x_tab) if end == "a" else (2 * r_out - x_tab, 2 * r_out - x_o)
            for side, (ya, yb) in (("upper", (rb, y_cut)), ("lower", (-y_cut, -rb))):
                bodies.append(Body(f"neck_{end}_{side}", "expanding", check_solid(x_box(n0, n1, ya, yb, z0, z1), "ring neck")))
        return bodies

    def to_params(self) -> RingParams:
        """The ring's printable parameters (what a layout's JSON stores)."""
        return RingParams(self.radius, self.t_expanding, self.t_rigid, self.height, self.printed_length,
                          self.extension, self.opening_ratio, self.partial)

    @classmethod
    def from_params(cls, params: RingParams, profile: "Profile | str | None" = None) -> "RingStretch":
        return cls(params.radius_mm, params.t_expanding_mm, params.t_rigid_mm, params.height_mm, profile,
                   partial=params.partial)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "radius_mm": self.radius,
            "t_expanding_mm": self.t_expanding,
            "t_rigid_mm": self.t_rigid,
            "height_mm": self.height,
            "printed_length_mm": self.printed_length,
            "activated_length_mm": self.activated_length,
            "extension_mm": self.extension,
            "opening_ratio": self.opening_ratio,
            "partial": self.partial,
        }

    def __repr__(self) -> str:
        part = ", partial" if self.partial else ""
        return f"RingStretch(radius={self.radius:.4g}, extension={self.extension:.4g} mm{part})"


def partial_chord(radius: "float | np.ndarray", kappa: "float | np.ndarray") -> "float | np.ndarray":
    """Chord (mm) of a half ring of centre-line radius ``radius`` whose curvature is relieved by ``kappa``
    (1/mm): ``2 sin(k S/2) / k``, ``k = 1/R - kappa``, ``S = pi R`` (``S`` when ``k`` -> 0)."""
    r = np.asarray(radius, float)
    k = 1.0 / r - np.asarray(kappa, float)
    S = np.pi * r
    small = np.abs(k * S) < 1e-8
    kk = np.where(small, 1.0, k)
    out = np.where(small, S, 2.0 * np.sin(kk * S / 2.0) / kk)
    return float(out) if out.ndim == 0 else out


def neck_relief(radius: float, t_expanding: float, t_rigid: float, height: float, neck: tuple[float, float],
                e_expanding: float, nu_expanding: float, e_rigid: float, nu_rigid: float) -> float:
    """Fraction of the swelling's curvature change a half ring realizes against its necks' bending:
    ``1 / (1 + k_n S / 2 EI)``, ``k_n = E H b^3 / 12 L`` (expanding necks, ``neck = (L, b)``), ``S = pi R``,
    ``EI`` the bilayer wall's (moduli in MPa, lengths in mm).  The mechanics' ring element uses it."""
    from ..physics.elements import LayeredStrip

    wall = LayeredStrip(height, [(0.0, t_expanding, e_expanding, nu_expanding),
                                 (t_expanding, t_expanding + t_rigid, e_rigid, nu_rigid)])
    ln, bn = neck
    k_n = e_expanding * height * bn**3 / 12 / ln
    return 1.0 / (1.0 + k_n * math.pi * radius / (2 * float(wall.ei_y)))


def _partial_search(p: Profile, e: float, tol: float, max_length: float, max_outer: float):
    """(R, t_e, t_r) of the partial ring on the printer grid extending within ``tol`` of ``e`` (mm)."""
    res = p.printer.xy_resolution
    grid = _layer_grid(id(p), p.ring.min_layer, p.ring.max_layer, res)
    te, tr = np.meshgrid(grid, grid, indexing="ij")
    te, tr = te.ravel(), tr.ravel()
    k = np.asarray(bilayer_curvature(p, te, tr))
    neck = NECK_LENGTH_VOXELS * res
    r_min = RingStretch.min_radius(p)
    best, key = None, None
    for n in range(1, int(2 * r_min / res) + 2):  # ring diameters in whole voxels, below the smallest full ring
        r = n * res / 2
        h = te + tr
        ok = (k * r < 1.0) & (k * r >= MIN_PARTIAL_OPENING) & (r - h / 2 > p.bar.diameter / 2 + neck + res) & (2 * r + h <= max_length + 1e-9)
        ok &= r + h / 2 <= max_outer + 1e-9
        if not ok.any():
            continue
        ext = np.asarray(partial_chord(r, k)) - 2 * r
        ok &= np.abs(ext - e) <= tol + 1e-12
        if not ok.any():
            continue
        # the necks' share: keep rings whose relieved chord (the mechanics') is within 4 % of the claim
        sw = swelling(p)
        for c in np.flatnonzero(ok):
            nk = (NECK_LENGTH_VOXELS * res, min(NECK_WIDTH_VOXELS * res, float(h[c])))
            f = neck_relief(r, float(te[c]), float(tr[c]), p.bar.diameter, nk, sw.e_wet, sw.nu_expanding, sw.e_rigid,
                            sw.nu_rigid)
            real = float(partial_chord(r, f * sw.bilayer_curvature(float(te[c]), float(tr[c]), 1.0))) - 2 * r
            ok[c] = abs(real - ext[c]) <= 0.04 * ext[c]
        if not ok.any():
            continue
        cand = np.flatnonzero(ok)
        i = max(cand, key=lambda c: (-round(abs(ext[c] - e), 9), k[c] * r))
        kk = (-round(abs(float(ext[i]) - e), 9), float(k[i] * r))
        if key is None or kk > key:
            best, key = (r, float(te[i]), float(tr[i])), kk
    return best
