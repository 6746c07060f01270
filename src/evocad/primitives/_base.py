"""Shared machinery of the primitives: validation, the profile default and the prototype cache."""

from __future__ import annotations

import math
import threading
from typing import Any, Callable, Hashable

import numpy as np

from ..errors import ParameterError, ResolutionError
from .._notebook import NotebookDisplay
from ..model import Body, Part, identity
from ..physics import stretch_transform
from ..profile import Profile, load_profile

__all__ = ["Primitive", "StretchPrimitive", "positive", "printable", "integer", "resolve_profile", "cached_part", "clear_cache"]

_CACHE: dict[Hashable, Part] = {}
_LOCK = threading.Lock()


def clear_cache() -> None:
    """Forget every cached prototype (tests and long-running sessions)."""
    with _LOCK:
        _CACHE.clear()


def cached_part(key: Hashable, build: Callable[[], Part]) -> Part:
    """Return the prototype part for ``key``, building it once."""
    with _LOCK:
        hit = _CACHE.get(key)
    if hit is not None:
        return hit
    part = build()
    with _LOCK:
        return _CACHE.setdefault(key, part)


def resolve_profile(profile: "Profile | str | None") -> Profile:
    return load_profile(profile)


def _num(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise ParameterError(name, value, "must be a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a number") from None
    if not math.isfinite(v):
        raise ParameterError(name, v, "must be a finite number")
    return v


def positive(name: str, value: Any, unit: str = "mm") -> float:
    """A finite number > 0."""
    v = _num(name, value)
    if v <= 0:
        raise ParameterError(name, v, f"must be > 0 {unit}".rstrip())
    return v


def printable(name: str, value: Any, profile: Profile, minimum: float | None = None) -> float:
    """A length at least the printer's resolution (or ``minimum`` if larger)."""
    v = positive(name, value)
    lo = max(profile.resolution, minimum or 0.0)
    if v < lo - 1e-12:
        raise ResolutionError(
            name, v, f"must be >= {lo:.4g} mm (printer resolution {profile.resolution:.4g} mm, profile {profile.name!r})"
        )
    return v


def integer(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ParameterError(name, value, "must be an integer")
    if value < lo or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"{lo}..{hi}"
        raise ParameterError(name, value, f"must be an integer {rng}")
    return value


class Primitive(NotebookDisplay):
    """Base of the primitives: immutable parameters, predictions, and a cached prototype.

    Subclasses set ``kind`` and implement ``_key()`` (hashable, from the quantized parameters) and
    ``_build()`` (returns the bodies in prototype coordinates).
    """

    kind: str = "primitive"
    profile: Profile

    def __setattr__(self, name: str, value: Any) -> None:
        if getattr(self, "_frozen", False):
            raise AttributeError(f"{type(self).__name__} is immutable; build a new one")
        object.__setattr__(self, name, value)

    def _freeze(self) -> None:
        object.__setattr__(self, "_frozen", True)

    # -- subclass hooks --
    def _key(self) -> Hashable:  # pragma: no cover - abstract
        raise NotImplementedError

    def _build(self) -> list[Body]:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- prototypes --
    def prototype(self) -> Part:
        """The primitive's bodies in its own frame (built once per distinct parameter set)."""
        key = (self.kind, id(self.profile), self._key())
        return cached_part(key, lambda: Part(self.name, tuple(self._build()), key, {"kind": self.kind}))

    @property
    def placement(self):
        """Location of the prototype inside :meth:`part` (identity unless the primitive is rotated)."""
        return identity()

    def part(self) -> Part:
        """The primitive as a :class:`~evocad.model.Part` (its bodies placed in the primitive's frame)."""
        proto = self.prototype()
        loc = self.placement
        if loc is identity():
            return proto
        return Part(proto.name, tuple(b.moved(loc) for b in proto.bodies), (proto.key, "placed"), proto.meta)

    def bodies(self) -> list[Body]:
        """The primitive's bodies: each with ``.name``, ``.material`` and ``.shape``."""
        return list(self.part().bodies)

    @property
    def name(self) -> str:
        return self.kind

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.profile is self.profile and other._key() == self._key() and \
            other._placement_key() == self._placement_key()

    def __hash__(self) -> int:
        return hash((type(self).__name__, id(self.profile), self._key(), self._placement_key()))

    def _placement_key(self) -> Hashable:
        return None

    def describe(self) -> dict[str, Any]:  # pragma: no cover - overridden
        return {"kind": self.kind}


class StretchPrimitive(Primitive):
    """Base of the stretching primitives (linear disk stack, bilayer ring): they lengthen along +X from
    ``printed_length`` by ``extension`` (mm), which subclasses define."""

    printed_length: float
    extension: float

    def transform(self, fraction: float = 0.0) -> np.ndarray:
        """Start face -> end face at activation ``fraction`` (4x4, mm; :mod:`evocad.physics`)."""
        return stretch_transform(self.printed_length, self.extension, fraction)
