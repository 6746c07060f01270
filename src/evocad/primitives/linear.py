"""The linear stretching primitive (paper Fig. 1A): a stack of rigid disks with expanding layers between.

Along +X: rigid disk, expanding layer, rigid disk, ..., rigid disk (``layers`` expanding layers and
``layers + 1`` rigid disks, all of the same diameter).  Each expanding layer grows from the profile's
dry to wet thickness (0.813 -> 1.245 mm: +0.432 mm per layer), so the extension is an integer number of
layer steps.  The strain (extension / printed length) is limited by the profile (30 %); the rigid disk
thickness sets it ("adjusting the ratio of the expanding material to the rigid portions").
"""

from __future__ import annotations

from typing import Any

from ..errors import ParameterError, StretchLimitError
from ..geometry import check_solid, x_cylinder
from ..model import Body
from ..profile import Profile
from ._base import StretchPrimitive, integer, positive, printable, resolve_profile
from .params import LinearParams

__all__ = ["LinearStretch"]


class LinearStretch(StretchPrimitive):
    """A linear disk stack.  Prefer :meth:`for_extension` to choosing the parameters by hand."""

    kind = "linear"

    def __init__(
        self,
        layers: int,
        rigid_thickness: float,
        diameter: float | None = None,
        profile: "Profile | str | None" = None,
    ):
        self.profile = p = resolve_profile(profile)
        self.layers = integer("layers", layers, 1, 10_000)
        self.rigid_thickness = printable("rigid_thickness", rigid_thickness, p)
        self.diameter = printable("diameter", p.linear.diameter if diameter is None else diameter, p)
        if self.strain > p.linear.max_strain + 1e-12:
            raise StretchLimitError(
                "rigid_thickness", self.rigid_thickness,
                f"gives a strain of {self.strain:.1%}, above the profile's linear limit of {p.linear.max_strain:.0%}; "
                f"thicker rigid disks (>= {self.min_rigid_thickness(self.layers, p):.4g} mm) keep it within",
                "for more stretch use RingStretch",
            )
        self._freeze()

    # ---- construction by function ------------------------------------------------------------------

    @staticmethod
    def min_rigid_thickness(layers: int, profile: Profile, strain: float | None = None) -> float:
        """Thinnest rigid disk (mm, on the printer grid) keeping the strain within ``strain``."""
        s = profile.linear.max_strain if strain is None else strain
        n = layers
        need = (n * profile.linear.step / s - n * profile.linear.layer_dry) / (n + 1)
        t = max(need, profile.linear.min_rigid_disk, profile.resolution)
        return profile.printer.snap(t, "up")

    @classmethod
    def for_extension(
        cls,
        mm: float,
        profile: "Profile | str | None" = None,
        *,
        strain: float | None = None,
        max_length: float | None = None,
        diameter: float | None = None,
    ) -> "LinearStretch":
        """The stack that lengthens by ``mm`` (to within half a layer step).

        ``strain`` is the design strain (default and maximum: the profile's limit); ``max_length`` the
        printed length available for it.  Asking more than the limit raises :class:`StretchLimitError`,
        which suggests :class:`RingStretch`.
        """
        p = resolve_profile(profile)
        e = positive("extension", mm)
        step = p.linear.step
        if e < step / 2:
            raise ParameterError(
                "extension", e,
                f"must be >= {step / 2:.4g} mm (half of one layer's {step:.4g} mm step, profile {p.name!r})",
            )
        lim = p.linear.max_strain
        s = lim if strain is None else positive("strain", strain, "")
        if s > lim + 1e-12:
            raise StretchLimitError("strain", s, f"the linear primitive is limited to {lim:.0%} (profile {p.name!r})",
                                    "use RingStretch.for_extension for more stretch")
        n = max(1, int(round(e / step)))
        t = cls.min_rigid_thickness(n, p, s)
        prim = cls(n, t, diameter, p)
        if max_length is not None:
            ml = positive("max_length", max_length)
            if prim.printed_length > ml + 1e-9:
                raise StretchLimitError(
                    "extension", e,
                    f"needs a {prim.printed_length:.4g} mm stack to stay within {s:.0%} strain but only "
                    f"{ml:.4g} mm is available (at most {ml * s:.4g} mm of linear stretch here)",
                    "use RingStretch for more stretch",
                )
        return prim

    # ---- predictions ---------------------------------------------------------------------------------

    @property
    def printed_length(self) -> float:
        """Length as printed (mm)."""
        p = self.profile.linear
        return self.layers * p.layer_dry + (self.layers + 1) * self.rigid_thickness

    @property
    def activated_length(self) -> float:
        """Length after full swelling (mm)."""
        p = self.profile.linear
        return self.layers * p.layer_wet + (self.layers + 1) * self.rigid_thickness

    @property
    def extension(self) -> float:
        """Lengthening on activation (mm): layers x (wet - dry) thickness."""
        return self.layers * self.profile.linear.step

    @property
    def strain(self) -> float:
        """Extension divided by printed length."""
        return self.extension / self.printed_length

    @property
    def name(self) -> str:
        return f"linear_{self.layers}x"

    # ---- geometry --------------------------------------------------------------------------------------

    def _key(self):
        return (self.layers, round(self.rigid_thickness, 9), round(self.diameter, 9))

    def _build(self) -> list[Body]:
        from .._build123d import Location

        p = self.profile.linear
        r = self.diameter / 2
        disk = check_solid(x_cylinder(r, 0.0, self.rigid_thickness), "linear rigid disk")
        layer = check_solid(x_cylinder(r, 0.0, p.layer_dry), "linear expanding layer")
        bodies = []
        x = 0.0
        for i in range(self.layers):
            bodies.append(Body(f"disk_{i}", "rigid", disk, Location((x, 0.0, 0.0))))
            x += self.rigid_thickness
            bodies.append(Body(f"layer_{i}", "expanding", layer, Location((x, 0.0, 0.0))))
            x += p.layer_dry
        bodies.append(Body(f"disk_{self.layers}", "rigid", disk, Location((x, 0.0, 0.0))))
        return bodies

    def to_params(self) -> LinearParams:
        """The stack's printable parameters (what a layout's JSON stores)."""
        return LinearParams(self.layers, self.rigid_thickness, self.diameter, self.printed_length, self.extension,
                            self.strain)

    @classmethod
    def from_params(cls, params: LinearParams, profile: "Profile | str | None" = None) -> "LinearStretch":
        return cls(params.layers, params.rigid_thickness_mm, params.diameter_mm, profile)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "layers": self.layers,
            "rigid_thickness_mm": self.rigid_thickness,
            "diameter_mm": self.diameter,
            "printed_length_mm": self.printed_length,
            "activated_length_mm": self.activated_length,
            "extension_mm": self.extension,
            "strain": self.strain,
        }

    def __repr__(self) -> str:
        return (f"LinearStretch(layers={self.layers}, rigid_thickness={self.rigid_thickness:.4g}, "
                f"extension={self.extension:.4g} mm)")
