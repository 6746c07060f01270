"""The spreads a tolerance run draws from: the profile's ``[tolerance]`` table
(:class:`~evocad.profile.tolerance.ToleranceSpec`, read with the profile) with overrides on top."""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any, Mapping

from evocad.errors import ParameterError, ProfileError
from evocad.profile.tolerance import ToleranceSpec

__all__ = ["ToleranceSpec", "spec_for", "exact_spreads"]


def spec_for(profile: Any, spreads: "ToleranceSpec | Mapping[str, Any] | None" = None) -> ToleranceSpec:
    """The spreads to draw from: ``spreads`` if it is a full :class:`ToleranceSpec`, else the profile's
    ``[tolerance]`` table (``profile.tolerance``) with ``spreads`` (a mapping of some of its keys) on top."""
    if isinstance(spreads, ToleranceSpec):
        return spreads
    if spreads is not None and not isinstance(spreads, Mapping):
        raise ParameterError("spreads", spreads, "must be a ToleranceSpec, a mapping of [tolerance] keys, or None")
    base = getattr(profile, "tolerance", None)
    if base is None:
        if spreads is not None and set(spreads) >= {f.name for f in fields(ToleranceSpec)}:
            return ToleranceSpec.from_mapping(spreads, where="spreads")
        raise ProfileError(
            f"profile {getattr(profile, 'name', '?')!r} has no [tolerance] table (print and material spreads); add one "
            "(see primitives/connex-hydrogel.toml) or pass every key in spreads",
            source=getattr(profile, "source", None))
    return base if not spreads else base.with_overrides(spreads)


def exact_spreads(spec: ToleranceSpec) -> ToleranceSpec:
    """``spec`` with every spread set to zero (each draw is the nominal design)."""
    off = tuple(sorted(set(spec.voxel_offsets) | {0}))
    p = tuple(1.0 if o == 0 else 0.0 for o in off)
    return replace(spec, voxel_offsets=off, gap_probabilities=p, layer_probabilities=p, modulus_relative_sd=0.0,
                   swelling_relative_sd=0.0)
