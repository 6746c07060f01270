"""The print and material spreads of a profile (its optional ``[tolerance]`` table), for tolerance runs.

A profile states how far its printer and materials stray from the design::

    [tolerance]
    voxel_offsets = [-1, 0, 1]             # integer XY-voxel errors of a printed stopper gap / layer
    gap_probabilities = [0.25, 0.5, 0.25]  # P(offset) for every fold joint's stopper gap
    layer_probabilities = [0.25, 0.5, 0.25]  # P(offset) for every linear / ring expanding layer
    modulus_relative_sd = 0.10             # normal, relative: rigid and expanding Young's moduli
    swelling_relative_sd = 0.05            # normal, relative: the swelling volume change (J - 1)
    truncate_sd = 2.0                      # normal draws are truncated at this many SDs

:func:`read_tolerance` reads it for :meth:`Profile.from_dict <evocad.profile.Profile.from_dict>` into
``Profile.tolerance`` (None when the table is absent); every bad value raises
:class:`~evocad.errors.ProfileError` naming the key and what is valid.  The tolerance job
(:mod:`evocad.app.tolerance`) draws from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np

from ..errors import ProfileError

__all__ = ["ToleranceSpec", "read_tolerance", "MAX_VOXEL_OFFSET"]

MAX_VOXEL_OFFSET = 3  # a linear stack's rigid disks (3 voxels at least) absorb at most this many voxels


@dataclass(frozen=True)
class ToleranceSpec:
    """Distributions of the print and material errors (voxels and relative fractions)."""

    voxel_offsets: tuple[int, ...]
    gap_probabilities: tuple[float, ...]
    layer_probabilities: tuple[float, ...]
    modulus_relative_sd: float
    swelling_relative_sd: float
    truncate_sd: float

    def __post_init__(self) -> None:
        _check(self, "tolerance")

    @classmethod
    def from_mapping(cls, raw: Mapping[str, Any], where: str = "tolerance", source: str | None = None) -> "ToleranceSpec":
        """Validate a raw table (keys as in the module docs)."""
        if not isinstance(raw, Mapping):
            raise ProfileError(f"must be a table, got {type(raw).__name__}", key=where, source=source)
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(raw) - set(names))
        if unknown:
            raise ProfileError(f"unknown key; valid keys: {', '.join(names)}", key=f"{where}.{unknown[0]}", source=source)
        missing = [n for n in names if n not in raw]
        if missing:
            raise ProfileError("missing key", key=f"{where}.{missing[0]}", source=source)
        values: dict[str, Any] = {}
        for n in names:
            v = raw[n]
            if n == "voxel_offsets":
                if not isinstance(v, (list, tuple)) or not v or any(isinstance(x, bool) or not isinstance(x, int) for x in v):
                    raise ProfileError(f"must be a list of integers (voxels), got {v!r}", key=f"{where}.{n}", source=source)
                values[n] = tuple(int(x) for x in v)
            elif n.endswith("probabilities"):
                if not isinstance(v, (list, tuple)) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
                    raise ProfileError(f"must be a list of numbers, got {v!r}", key=f"{where}.{n}", source=source)
                values[n] = tuple(float(x) for x in v)
            else:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ProfileError(f"must be a number, got {v!r}", key=f"{where}.{n}", source=source)
                values[n] = float(v)
        _check(SimpleNamespace(**values), where, source)
        return cls(**values)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "ToleranceSpec":
        """A copy with some keys replaced (validated like the profile's table)."""
        return ToleranceSpec.from_mapping({**self.to_dict(), **dict(overrides)}, where="spreads")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: list(getattr(self, f.name)) if isinstance(getattr(self, f.name), tuple) else getattr(self, f.name)
                for f in fields(self)}

    @property
    def is_exact(self) -> bool:
        """True when nothing varies: every draw is the nominal design."""
        zero = self.voxel_offsets.index(0) if 0 in self.voxel_offsets else None
        certain = zero is not None and self.gap_probabilities[zero] == 1.0 and self.layer_probabilities[zero] == 1.0
        return certain and self.modulus_relative_sd == 0.0 and self.swelling_relative_sd == 0.0

    def cumulative(self, which: str) -> np.ndarray:
        """Cumulative probabilities of ``voxel_offsets`` for ``'gap'`` or ``'layer'``."""
        p = np.asarray(self.gap_probabilities if which == "gap" else self.layer_probabilities, float)
        return np.cumsum(p)


def _check(s: Any, where: str, source: str | None = None) -> None:
    def bad(key: str, msg: str) -> ProfileError:
        return ProfileError(msg, key=f"{where}.{key}", source=source)

    off = s.voxel_offsets
    if len(set(off)) != len(off) or any(abs(o) > MAX_VOXEL_OFFSET for o in off):
        raise bad("voxel_offsets", f"must be distinct integers within -{MAX_VOXEL_OFFSET}..{MAX_VOXEL_OFFSET} voxels, got {list(off)}")
    for key in ("gap_probabilities", "layer_probabilities"):
        p = getattr(s, key)
        if len(p) != len(off):
            raise bad(key, f"needs one probability per voxel offset ({len(off)}: {list(off)}), got {len(p)}")
        if any(not math.isfinite(x) or x < 0 for x in p) or abs(sum(p) - 1.0) > 1e-9:
            raise bad(key, f"must be probabilities >= 0 that sum to 1, got {list(p)}")
    if not (math.isfinite(s.truncate_sd) and 0 < s.truncate_sd <= 10):
        raise bad("truncate_sd", f"must satisfy 0 < truncate_sd <= 10 (standard deviations), got {s.truncate_sd:g}")
    for key in ("modulus_relative_sd", "swelling_relative_sd"):
        v = getattr(s, key)
        if not math.isfinite(v) or v < 0 or v * s.truncate_sd >= 1.0:
            raise bad(key, f"must be >= 0 with {key} x truncate_sd < 1 (a modulus or swelling cannot reach zero), got {v:g}")


def read_tolerance(r: Any) -> "ToleranceSpec | None":
    """The ``[tolerance]`` table through the profile's reader ``r`` (every key noted, so a misspelt one is
    refused like any other profile key), or None when the profile has none."""
    if r.get("tolerance", None) is None:
        return None
    r.table("tolerance")
    values = {f.name: r.get(f"tolerance.{f.name}") for f in fields(ToleranceSpec)}
    return ToleranceSpec.from_mapping(values, where="tolerance", source=r.source)
