"""The assembly data model: bodies, parts (reusable prototypes) and placed instances.

* A :class:`Body` is one solid of one material, with a name.  Its ``solid`` is prototype geometry in the
  body's own coordinates; ``location`` places it inside its part.  ``body.shape`` is the placed
  build123d shape (it shares the prototype's topology: no geometry is copied).
* A :class:`Part` is a named group of bodies built once (a primitive, a node, a bar).
* An :class:`Assembly` places parts (and sub-assemblies) by :class:`build123d.Location`.

Exporters and the viewer accept any of: a primitive (anything with ``.part()``), a list of bodies, a
:class:`Part` or an :class:`Assembly`; :func:`as_assembly` does the conversion.  Units: millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Hashable, Iterable, Iterator, Mapping, Sequence, Union

import numpy as np
from build123d import Location, Shape

from .errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from .profile import Material, Profile

__all__ = [
    "Body",
    "Part",
    "Instance",
    "Assembly",
    "Placement",
    "as_assembly",
    "location_from_matrix",
    "location_matrix",
    "IDENTITY",
]

IDENTITY = Location()


def location_matrix(loc: Location) -> np.ndarray:
    """4x4 homogeneous matrix (mm) of a build123d Location."""
    t = loc.wrapped.Transformation()
    m = np.eye(4)
    for i in range(3):
        for j in range(4):
            m[i, j] = t.Value(i + 1, j + 1)
    return m


def location_from_matrix(m: "np.ndarray | Sequence[Sequence[float]]") -> Location:
    """Location from a 4x4 (or 3x4) rigid transform; the rotation block must be orthonormal."""
    from OCP.gp import gp_Trsf
    from OCP.TopLoc import TopLoc_Location

    a = np.asarray(m, dtype=float)
    r = a[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
        raise ParameterError("matrix", "non-rigid", "the rotation part must be a proper rotation")
    t = gp_Trsf()
    t.SetValues(*(float(x) for x in a[0, :4]), *(float(x) for x in a[1, :4]), *(float(x) for x in a[2, :4]))
    return Location(TopLoc_Location(t))


@dataclass(frozen=True, eq=False)
class Body:
    """One named solid of one material.

    ``material`` is a key of the profile's materials (``"rigid"`` or ``"expanding"``).
    """

    name: str
    material: str
    solid: Shape
    location: Location = field(default=IDENTITY)

    @property
    def shape(self) -> Shape:
        """The placed build123d shape (shares the prototype's topology)."""
        if self.location is IDENTITY:
            return self.solid
        return self.solid.moved(self.location)

    def moved(self, loc: Location, name: str | None = None) -> "Body":
        """The same prototype placed at ``loc * self.location``."""
        return Body(name or self.name, self.material, self.solid, loc * self.location)

    @property
    def volume(self) -> float:
        """Volume in mm^3."""
        return float(self.solid.volume)

    def __repr__(self) -> str:
        return f"Body({self.name!r}, {self.material!r})"


@dataclass(frozen=True, eq=False)
class Part:
    """A named group of bodies built once and placed many times (a prototype)."""

    name: str
    bodies: tuple[Body, ...]
    key: Hashable = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.bodies:
            raise ParameterError("bodies", (), "a part needs at least one body")

    def __repr__(self) -> str:
        return f"Part({self.name!r}, {len(self.bodies)} bodies)"


@dataclass(frozen=True, eq=False)
class Instance:
    """A part or sub-assembly placed at a location, under an instance name."""

    item: "Part | Assembly"
    location: Location
    name: str


@dataclass(frozen=True)
class Placement:
    """A body at its world location, with its full instance path (for flat exports)."""

    body: Body
    location: Location  # world location of the body's prototype solid
    path: tuple[str, ...]

    @property
    def shape(self) -> Shape:
        return self.body.solid.moved(self.location)


class Assembly:
    """A tree of placed parts.  ``materials`` maps the bodies' material keys to their properties."""

    def __init__(self, name: str, materials: "Mapping[str, Material] | None" = None,
                 instances: Iterable[Instance] = (), meta: Mapping[str, Any] | None = None):
        self.name = name
        self.instances: list[Instance] = list(instances)
        self._materials = dict(materials) if materials is not None else None
        self.meta: dict[str, Any] = dict(meta or {})

    @property
    def materials(self) -> "Mapping[str, Material]":
        if self._materials is None:
            from .profile import load_profile

            self._materials = dict(load_profile().materials)
        return self._materials

    def add(self, item: "Part | Assembly", location: Location = IDENTITY, name: str | None = None) -> Instance:
        """Place a part or sub-assembly; returns the instance."""
        inst = Instance(item, location, name or f"{item.name}_{len(self.instances)}")
        self.instances.append(inst)
        return inst

    # ---- traversal ---------------------------------------------------------------------------------

    def placements(self) -> Iterator[Placement]:
        """Every body at its world location (depth first, in insertion order)."""
        yield from self._walk(IDENTITY, (self.name,))

    def _walk(self, loc: Location, path: tuple[str, ...]) -> Iterator[Placement]:
        for inst in self.instances:
            wl = loc * inst.location
            if isinstance(inst.item, Assembly):
                yield from inst.item._walk(wl, path + (inst.name,))
            else:
                for b in inst.item.bodies:
                    yield Placement(b, wl * b.location, path + (inst.name, b.name))

    def parts(self) -> list[Part]:
        """Distinct parts (prototypes) used anywhere in the tree, in first-use order."""
        seen: dict[int, Part] = {}

        def rec(a: Assembly) -> None:
            for inst in a.instances:
                if isinstance(inst.item, Assembly):
                    rec(inst.item)
                else:
                    seen.setdefault(id(inst.item), inst.item)

        rec(self)
        return list(seen.values())

    def bodies(self) -> list[Body]:
        """Every body at its world location, as :class:`Body` objects named by instance path."""
        return [Body("/".join(p.path[1:]), p.body.material, p.body.solid, p.location) for p in self.placements()]

    def count(self) -> dict[str, int]:
        """Instance and body counts (for reports)."""
        n_bodies = 0
        n_inst = 0

        def rec(a: Assembly) -> None:
            nonlocal n_bodies, n_inst
            for inst in a.instances:
                n_inst += 1
                if isinstance(inst.item, Assembly):
                    rec(inst.item)
                else:
                    n_bodies += len(inst.item.bodies)

        rec(self)
        distinct = {id(b.solid) for p in self.parts() for b in p.bodies}
        return {"instances": n_inst, "bodies": n_bodies, "parts": len(self.parts()), "distinct_solids": len(distinct)}

    def __repr__(self) -> str:
        return f"Assembly({self.name!r}, {len(self.instances)} instances)"

    # ---- interoperability --------------------------------------------------------------------------

    def to_build123d(self):
        """A build123d Compound tree (labels and colours set), e.g. for ocp-vscode or build123d export."""
        from build123d import Color, Compound

        mats = self.materials

        def rec(a: Assembly, loc: Location) -> Compound:
            children = []
            for inst in a.instances:
                if isinstance(inst.item, Assembly):
                    c = rec(inst.item, inst.location)
                    children.append(c)
                else:
                    subs = []
                    for b in inst.item.bodies:
                        s = b.solid.moved(b.location)
                        s.label = b.name
                        m = mats.get(b.material)
                        if m is not None:
                            s.color = Color(*m.rgb)
                        subs.append(s)
                    c = Compound(children=subs, label=inst.name)
                    c = c.moved(inst.location)
                    c.label = inst.name
                    children.append(c)
            comp = Compound(children=children, label=a.name)
            return comp.moved(loc) if loc is not IDENTITY else comp

        return rec(self, IDENTITY)

    def to_cadquery(self):
        """A :class:`cadquery.Assembly` with one entry per placed body (names, colours, locations).

        cadquery keys its parts on (colour, shape), so material data beyond the colour travels in the
        part names (``<body>@<material>``); use :func:`evocad.export_step` for files with materials.
        """
        import cadquery as cq

        mats = self.materials
        root = cq.Assembly(name=self.name)
        for i, pl in enumerate(self.placements()):
            m = mats.get(pl.body.material)
            color = cq.Color(*m.rgb) if m is not None else None
            name = "/".join(pl.path[1:]) + f"@{pl.body.material}"
            root.add(
                cq.Shape.cast(pl.body.solid.wrapped),
                name=name if name not in root.objects else f"{name}#{i}",
                loc=cq.Location(pl.location.wrapped),
                color=color,
            )
        return root


AssemblyLike = Union["Assembly", Part, Body, Sequence[Body], Any]


def as_assembly(obj: Any, name: str | None = None, profile: "Profile | None" = None) -> Assembly:
    """Convert a primitive, part, body list or assembly into an :class:`Assembly`."""
    if isinstance(obj, Assembly):
        return obj
    mats = dict(profile.materials) if profile is not None else None
    if isinstance(obj, Part):
        a = Assembly(name or obj.name, mats)
        a.add(obj, IDENTITY, obj.name)
        return a
    if isinstance(obj, Body):
        obj = [obj]
    if hasattr(obj, "assembly") and callable(obj.assembly):  # coupons, layouts' assemblies
        a = obj.assembly()
        if isinstance(a, Assembly):
            return a
    if hasattr(obj, "part") and callable(obj.part):
        part = obj.part()
        prof = getattr(obj, "profile", None) or profile
        a = Assembly(name or part.name, dict(prof.materials) if prof is not None else mats)
        a.add(part, IDENTITY, part.name)
        return a
    if isinstance(obj, (list, tuple)) and obj and all(isinstance(b, Body) for b in obj):
        part = Part(name or "bodies", tuple(obj))
        a = Assembly(name or "bodies", mats)
        a.add(part, IDENTITY, part.name)
        return a
    raise ParameterError(
        "obj", type(obj).__name__,
        "expected a primitive, a Part, a Body, a non-empty list of Body or an Assembly",
    )
