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
    ):
        self.profile = p = resolve_profile(profile)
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
        if self.opening_ratio < 1.0 - 1e-12:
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
        """Span after activation (mm): half the centre-line circumference plus the wall, ``pi R + h``."""
        return math.pi * self.radius + self.thickness

    @property
    def extension(self) -> float:
        """Lengthening on activation (mm): ``(pi - 2) R``."""
        return self.activated_length - self.printed_length

    @property
    def name(self) -> str:
        return f"ring_R{self.radius:.4f}"

    # ---- geometry ------------------------------------------------------------------------------------

    def _key(self):
        return (round(self.radius, 9), round(self.t_expanding, 9), round(self.t_rigid, 9), round(self.height, 9))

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
                          self.extension, self.opening_ratio)

    @classmethod
    def from_params(cls, params: RingParams, profile: "Profile | str | None" = None) -> "RingStretch":
        return cls(params.radius_mm, params.t_expanding_mm, params.t_rigid_mm, params.height_mm, profile)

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
        }

    def __repr__(self) -> str:
        return f"RingStretch(radius={self.radius:.4g}, extension={self.extension:.4g} mm)"
