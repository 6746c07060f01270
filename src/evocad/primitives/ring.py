"""The ring stretching primitive (paper Fig. 1B): a bilayer ring that swells open into a bar.

Geometry (prototype frame, along +X): a ring in the XY plane, centred at ``x = R + h/2``, whose wall is a
bilayer of total radial thickness ``h = t_expanding + t_rigid`` around the centre-line radius ``R``: the
expanding layer inside, the rigid layer outside.  Two short rigid tabs (bar diameter) join the ring to the
bars at ``x = 0`` and ``x = printed_length``; the ring is as tall (Z) as a bar is thick.

Activation (paper): "half of its circumference becomes the deformed length".  Each half ring (centre-line
length ``pi R``) straightens, so the primitive grows from ``2R + h`` to ``pi R + h``: an extension of
``(pi - 2) R``.

Sizing (Timoshenko 1925): straightening a ring of radius ``R`` takes a swelling-induced curvature change of
``1/R``.  evocad searches the printable layer thicknesses (multiples of the XY voxel between the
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
from ..geometry import check_solid, cut, fuse, x_cylinder, z_cylinder
from ..model import Body
from ..physics import stretch_transform
from ..profile import Profile
from ._base import Primitive, positive, printable, resolve_profile
from .params import RingParams

__all__ = ["RingStretch"]


@lru_cache(maxsize=64)
def _layer_grid(profile_id: int, lo: float, hi: float, res: float) -> np.ndarray:
    n0 = max(1, math.ceil(lo / res - 1e-9))
    n1 = max(n0, math.floor(hi / res + 1e-9))
    return np.arange(n0, n1 + 1) * res


class RingStretch(Primitive):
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
        k = np.asarray(p.timoshenko_curvature(te, tr))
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
        k = np.asarray(p.timoshenko_curvature(te, tr))
        # need k >= 1/R and R >= h/2 + bar/2
        r_needed = np.maximum(1.0 / k, (te + tr) / 2 + p.bar.diameter / 2)
        return float(r_needed.min())

    @classmethod
    def for_extension(cls, mm: float, profile: "Profile | str | None" = None) -> "RingStretch":
        """The ring that lengthens by ``mm`` (``(pi - 2) R``, ring diameter on the printer grid)."""
        p = resolve_profile(profile)
        e = positive("extension", mm)
        r = e / (math.pi - 2)
        diameter = p.printer.snap(2 * r, "nearest")
        r_q = max(diameter, p.resolution) / 2
        r_min = cls.min_radius(p)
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
        return float(self.profile.timoshenko_curvature(self.t_expanding, self.t_rigid))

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

    def _build(self) -> list[Body]:
        p = self.profile
        h = self.thickness
        r_in = self.radius - h / 2
        r_mid = r_in + self.t_expanding
        r_out = self.radius + h / 2
        xc = r_out
        z0, z1 = -self.height / 2, self.height / 2
        rb = p.bar.diameter / 2

        def annulus(a: float, b: float):
            return cut(z_cylinder(b, z0, z1, (xc, 0.0)), [z_cylinder(a, z0 - 1, z1 + 1, (xc, 0.0))])

        rigid_ring = annulus(r_mid, r_out)
        # tabs: bar-diameter stubs from the end planes into the rigid layer (never into the expanding one:
        # every tab point is at least t_rigid inside the outer face, i.e. outside radius r_mid)
        tab_a = x_cylinder(rb, 0.0, self.t_rigid)
        tab_b = x_cylinder(rb, 2 * r_out - self.t_rigid, 2 * r_out)
        rigid = check_solid(fuse([rigid_ring, tab_a, tab_b]), "ring rigid layer")
        expanding = check_solid(annulus(r_in, r_mid), "ring expanding layer")
        return [Body("ring_rigid", "rigid", rigid), Body("ring_expanding", "expanding", expanding)]

    def to_params(self) -> RingParams:
        """The ring's printable parameters (what a layout's JSON stores)."""
        return RingParams(self.radius, self.t_expanding, self.t_rigid, self.height, self.printed_length,
                          self.extension, self.opening_ratio)

    @classmethod
    def from_params(cls, params: RingParams, profile: "Profile | str | None" = None) -> "RingStretch":
        return cls(params.radius_mm, params.t_expanding_mm, params.t_rigid_mm, params.height_mm, profile)

    def transform(self, fraction: float = 0.0) -> np.ndarray:
        """Start face -> end face at activation ``fraction`` (4x4, mm; :mod:`evocad.physics`)."""
        return stretch_transform(self.printed_length, self.extension, fraction)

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
