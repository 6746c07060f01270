"""Helpers shared by the exporters: input conversion, material checks and the distinct-prototype walk."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Iterator, Mapping

import numpy as np

from ..errors import ExportError
from ..model import Assembly, Body, Part, UniqueNames, as_assembly, identifier, location_matrix

if TYPE_CHECKING:  # pragma: no cover
    from ..profile import Material

__all__ = ["resolve", "solid_key", "solid_frame", "Prototypes", "collect", "part_instances", "safe_name", "materials_of",
           "identifier", "UniqueNames"]


def resolve(obj: Any) -> Assembly:
    """Any exportable object (primitive, Part, Body, list of Body, Assembly) as an :class:`Assembly`."""
    return as_assembly(obj)


def solid_key(body: Body) -> tuple[int, str]:
    """Identity of a body's prototype geometry: the solid object shared by every instance, and its material.

    Bodies that share a solid but differ in material (unusual) get separate products/mesh objects, so the
    material stays per product.
    """
    return (id(body.solid), body.material)


def solid_frame(body: Body) -> np.ndarray:
    """4x4 matrix (mm) of the solid's own ``TopoDS`` location (identity for freshly built solids)."""
    from .._build123d import Location

    return location_matrix(Location(body.solid.wrapped.Location()))


def materials_of(asm: Assembly) -> "Mapping[str, Material]":
    """The assembly's material table, checked to cover every body's material key."""
    mats = asm.materials
    missing: dict[str, str] = {}
    for part in asm.parts():
        for b in part.bodies:
            if b.material not in mats:
                missing.setdefault(b.material, f"{part.name}/{b.name}")
    if missing:
        known = ", ".join(mats) or "(none)"
        detail = "; ".join(f"{m!r} (body {where})" for m, where in missing.items())
        raise ExportError(f"cannot export {asm.name!r}: unknown material {detail}; the profile has: {known}")
    return mats


@dataclass
class Prototypes:
    """The distinct geometry of an assembly tree, each item once, in first-use order."""

    solids: dict[tuple[int, str], Body] = field(default_factory=dict)  # key -> first body using the solid
    parts: dict[int, Part] = field(default_factory=dict)
    assemblies: dict[int, Assembly] = field(default_factory=dict)  # post-order: children before parents


def collect(asm: Assembly) -> Prototypes:
    """Distinct solids, parts and (sub-)assemblies of ``asm``; sub-assemblies before their parents.

    Raises :class:`ExportError` if an assembly contains itself.
    """
    out = Prototypes()
    stack: list[int] = []

    def rec(a: Assembly) -> None:
        if id(a) in out.assemblies:
            return
        if id(a) in stack:
            raise ExportError(f"cannot export: assembly {a.name!r} contains itself")
        stack.append(id(a))
        for inst in a.instances:
            item = inst.item
            if isinstance(item, Assembly):
                rec(item)
            elif isinstance(item, Part):
                if id(item) not in out.parts:
                    out.parts[id(item)] = item
                    for b in item.bodies:
                        out.solids.setdefault(solid_key(b), b)
            else:
                raise ExportError(f"cannot export: instance {inst.name!r} holds a {type(item).__name__}, not a Part or Assembly")
        stack.pop()
        out.assemblies[id(a)] = a

    rec(asm)
    return out


def part_instances(asm: Assembly) -> Iterator[tuple[Part, np.ndarray, tuple[str, ...]]]:
    """Every placed part with its world matrix (4x4, mm) and instance path, depth first."""

    def rec(a: Assembly, m: np.ndarray, path: tuple[str, ...]) -> Iterator[tuple[Part, np.ndarray, tuple[str, ...]]]:
        for inst in a.instances:
            wm = m @ location_matrix(inst.location)
            if isinstance(inst.item, Assembly):
                yield from rec(inst.item, wm, path + (inst.name,))
            else:
                yield inst.item, wm, path + (inst.name,)

    yield from rec(asm, np.eye(4), (asm.name,))


_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_name(text: str) -> str:
    """A file-name-safe version of ``text`` (runs of other characters become ``_``)."""
    s = _UNSAFE.sub("_", text).strip("._")
    return s or "model"
