"""The rigid bar: a round cylinder of rigid material along +X (paper: "the bars are round cylinders")."""

from __future__ import annotations

import math
from typing import Any

from ..geometry import check_solid, x_cylinder
from ..model import Body
from ..profile import Profile
from ._base import Primitive, printable, resolve_profile

__all__ = ["Bar"]


class Bar(Primitive):
    """A rigid round bar from x = 0 to x = ``length`` (mm), ``diameter`` default from the profile."""

    kind = "bar"

    def __init__(self, length: float, diameter: float | None = None, profile: "Profile | str | None" = None):
        self.profile = resolve_profile(profile)
        self.length = printable("length", length, self.profile)
        d = self.profile.bar.diameter if diameter is None else diameter
        self.diameter = printable("diameter", d, self.profile)
        self._freeze()

    @property
    def name(self) -> str:
        return f"bar_L{self.length:.4f}_D{self.diameter:.4f}"

    @property
    def printed_length(self) -> float:
        """Length as printed (mm); rigid bars do not change length."""
        return self.length

    @property
    def activated_length(self) -> float:
        return self.length

    @property
    def volume(self) -> float:
        """Exact volume (mm^3)."""
        return math.pi * (self.diameter / 2) ** 2 * self.length

    def _key(self):
        return (round(self.length, 9), round(self.diameter, 9))

    def _build(self) -> list[Body]:
        s = check_solid(x_cylinder(self.diameter / 2, 0.0, self.length), "bar")
        return [Body("bar", "rigid", s)]

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "length_mm": self.length, "diameter_mm": self.diameter}

    def __repr__(self) -> str:
        return f"Bar(length={self.length:g}, diameter={self.diameter:g})"
