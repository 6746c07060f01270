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

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Hashable, Iterable, Iterator, Mapping, Sequence, Union

import numpy as np

from ._notebook import NotebookDisplay
from .errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from build123d import Location, Shape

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
    "trsf_matrix",
    "IDENTITY",
    "identity",
    "identifier",
    "UniqueNames",
    "NotebookDisplay",
]

_IDENTITY: "Location | None" = None


def identity() -> "Location":
    """The identity :class:`build123d.Location`, one shared object (``loc is IDENTITY`` tests skip a
    transform).  Made on first use, so that importing the data model (the layout solver's primitives do)
    does not load the CAD kernel; ``evocad.model.IDENTITY`` is the same object."""
    global _IDENTITY
    if _IDENTITY is None:
        from ._build123d import Location

        _IDENTITY = Location()
    return _IDENTITY


def __getattr__(name: str) -> Any:
    if name == "IDENTITY":
        return identity()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

_NON_IDENT = re.compile(r"[^A-Za-z0-9_]+")


def identifier(text: str) -> str:
    """``text`` as an identifier CAD tools accept: letters, digits and ``_`` only, no leading digit.

    Runs of other characters (``/``, ``@``, ``.``, ``-``, spaces) become one ``_``; a leading digit gets a
    ``n`` prefix; an empty result is ``"item"``.  cadquery's selectors and constraints parse such names.
    """
    s = _NON_IDENT.sub("_", str(text)).strip("_")
    if not s:
        return "item"
    return f"n{s}" if s[0].isdigit() else s


class UniqueNames:
    """Hands out unique identifiers: the first use of a name keeps it, later ones get ``_2``, ``_3`` ..."""

    def __init__(self) -> None:
        self._used: set[str] = set()
        self._next: dict[str, int] = {}

    def __call__(self, text: str) -> str:
        base = identifier(text)
        name = base
        k = self._next.get(base, 1)
        while name in self._used:
            k += 1
            name = f"{base}_{k}"
        self._next[base] = k
        self._used.add(name)
        return name



def trsf_matrix(trsf: Any) -> np.ndarray:
    """4x4 homogeneous matrix (mm) of an OCCT ``gp_Trsf``."""
    m = np.eye(4)
    for i in range(3):
        for j in range(4):
            m[i, j] = trsf.Value(i + 1, j + 1)
    return m


def location_matrix(loc: Location) -> np.ndarray:
    """4x4 homogeneous matrix (mm) of a build123d Location."""
    return trsf_matrix(loc.wrapped.Transformation())


def location_from_matrix(m: "np.ndarray | Sequence[Sequence[float]]") -> Location:
    """Location from a 4x4 (or 3x4) rigid transform; the rotation block must be orthonormal (to 1e-9)
    with determinant +1.  Checked in plain floats and set straight into a ``gp_Trsf`` (a grid places
    thousands: ``np.allclose`` per call was ten times the rest)."""
    from ._build123d import Location
    from OCP.gp import gp_Trsf
    from OCP.TopLoc import TopLoc_Location

    (a, b, c, x), (d, e, f, y), (g, h, i, z) = np.asarray(m, dtype=float)[:3, :4].tolist()
    err = max(abs(a * a + b * b + c * c - 1.0), abs(d * d + e * e + f * f - 1.0), abs(g * g + h * h + i * i - 1.0),
              abs(a * d + b * e + c * f), abs(a * g + b * h + c * i), abs(d * g + e * h + f * i))
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if not err <= 1e-9 or det < 0:  # "not <=" also catches NaN
        raise ParameterError("matrix", "non-rigid", "the rotation part must be a proper rotation")
    t = gp_Trsf()
    t.SetValues(a, b, c, x, d, e, f, y, g, h, i, z)
    return Location(TopLoc_Location(t))


@dataclass(frozen=True, eq=False)
class Body:
    """One named solid of one material.

    ``material`` is a key of the profile's materials (``"rigid"`` or ``"expanding"``).  ``solid`` is the
    *prototype*: the unplaced geometry in the body's own coordinates, shared by every instance (never
    copied); ``location`` places it in its part, and :attr:`shape` is the placed shape.
    """

    name: str
    material: str
    solid: Shape
    location: Location = field(default=None)  # type: ignore[assignment]  (None: IDENTITY)

    def __post_init__(self) -> None:
        if self.location is None:
            object.__setattr__(self, "location", identity())

    @property
    def shape(self) -> Shape:
        """The placed build123d shape, ``solid`` moved by ``location`` (shares the prototype's topology)."""
        if self.location is identity():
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
class Part(NotebookDisplay):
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


class Assembly(NotebookDisplay):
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

    def add(self, item: "Part | Assembly", location: "Location | None" = None, name: str | None = None) -> Instance:
        """Place a part or sub-assembly at ``location`` (None: IDENTITY); returns the instance."""
        inst = Instance(item, identity() if location is None else location, name or f"{item.name}_{len(self.instances)}")
        self.instances.append(inst)
        return inst

    # ---- traversal ---------------------------------------------------------------------------------

    def placements(self) -> Iterator[Placement]:
        """Every body at its world location (depth first, in insertion order)."""
        yield from self._walk(identity(), (self.name,))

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
        from ._build123d import Color, Compound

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
            return comp.moved(loc) if loc is not identity() else comp

        return rec(self, identity())

    def to_cadquery(self):
        """A :class:`cadquery.Assembly` with the same hierarchy (e.g. ``nodes``/``bars``/``joints``, one
        sub-assembly per placed part, one leaf per body), locations, colours and materials.

        Every name is a unique identifier (letters, digits, ``_``; :func:`identifier`), so cadquery's
        selectors and constraints accept them, e.g. ``asm.constrain("joints/j3/j3_bar_a@faces@>Z", ...)``.
        Leaf names are ``<part instance>_<body>``.
        """
        import cadquery as cq

        mats = self.materials
        names = UniqueNames()
        cq_mats: dict[str, Any] = {}

        def material(key: str):
            m = mats.get(key)
            if m is None:
                return None, None
            if key not in cq_mats:
                cq_mats[key] = cq.Material(name=key, description=m.printer_material, density=m.density * 1000.0,
                                           densityUnit="kg/m^3")
            return cq.Color(*m.rgb), cq_mats[key]

        def rec(a: "Assembly", node: Any) -> None:
            for inst in a.instances:
                sub = cq.Assembly(name=names(inst.name), loc=cq.Location(inst.location.wrapped))
                if isinstance(inst.item, Assembly):
                    rec(inst.item, sub)
                else:
                    for b in inst.item.bodies:
                        color, mat = material(b.material)
                        sub.add(cq.Shape.cast(b.solid.wrapped), name=names(f"{inst.name}_{b.name}"),
                                loc=cq.Location(b.location.wrapped), color=color, material=mat)
                node.add(sub)

        root = cq.Assembly(name=names(self.name))
        rec(self, root)
        return root


AssemblyLike = Union["Assembly", Part, Body, Sequence[Body], Any]


def as_assembly(obj: Any, name: str | None = None, profile: "Profile | None" = None) -> Assembly:
    """Convert a primitive, part, body list or assembly into an :class:`Assembly`."""
    if isinstance(obj, Assembly):
        return obj
    mats = dict(profile.materials) if profile is not None else None
    if isinstance(obj, Part):
        a = Assembly(name or obj.name, mats)
        a.add(obj, identity(), obj.name)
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
        a.add(part, identity(), part.name)
        return a
    foreign = _from_foreign(obj, name, mats)
    if foreign is not None:
        return foreign
    if isinstance(obj, (list, tuple)) and obj and all(isinstance(b, Body) for b in obj):
        part = Part(name or "bodies", tuple(obj))
        a = Assembly(name or "bodies", mats)
        a.add(part, identity(), part.name)
        return a
    raise ParameterError(
        "obj", type(obj).__name__,
        "expected a primitive, a Part, a Body, a non-empty list of Body, an Assembly, a build123d shape "
        "(Solid, Part, Compound) or a cadquery Workplane/Assembly",
    )


def _material_key(shape: Any, color: Any, mats: "Mapping[str, Material]") -> str:
    """The material of a foreign solid: its ``material`` (a key or an object with ``.name``) or label if
    that names a profile material, else the material whose colour is nearest, else the first material."""
    for cand in (getattr(shape, "material", None), getattr(shape, "label", None)):
        key = getattr(cand, "name", cand)
        if isinstance(key, str) and key in mats:
            return key
    if color is not None and mats:
        rgb = np.asarray(color[:3], dtype=float)
        return min(mats, key=lambda k: float(np.sum((np.asarray(mats[k].rgb) - rgb) ** 2)))
    return next(iter(mats))


def _b3d_color(shape: Any) -> "tuple[float, ...] | None":
    c = getattr(shape, "color", None)
    if c is None:
        return None
    try:
        return tuple(c)
    except TypeError:
        return tuple(c.to_tuple()) if hasattr(c, "to_tuple") else None


def _from_foreign(obj: Any, name: str | None, mats: "dict[str, Material] | None") -> "Assembly | None":
    """build123d shapes (labelled trees kept as sub-assemblies) and cadquery Workplanes/Assemblies."""
    from ._build123d import Shape

    mod = type(obj).__module__ or ""
    if not (isinstance(obj, Shape) or mod.startswith("cadquery")):
        return None
    if mats is None:
        from .profile import load_profile

        mats = dict(load_profile().materials)
    names = UniqueNames()
    if isinstance(obj, Shape):
        return _from_build123d(obj, name, mats, names)
    if mod.startswith("cadquery"):
        import cadquery as cq

        if isinstance(obj, cq.Workplane):
            solids = [s for v in obj.vals() if isinstance(v, cq.Shape) for s in v.Solids()]
            if not solids:
                raise ParameterError("obj", "Workplane", "the cadquery Workplane holds no solids")
            from ._build123d import Solid

            bodies = tuple(Body(names(f"solid_{i}"), _material_key(None, None, mats), Solid(s.wrapped))
                           for i, s in enumerate(solids))
            a = Assembly(name or "workplane", mats)
            a.add(Part(name or "workplane", bodies), identity(), name or "workplane")
            return a
        if isinstance(obj, cq.Assembly):
            return _from_cq_assembly(obj, name, mats, names)
    return None


def _from_build123d(shape: Shape, name: str | None, mats: "dict[str, Material]", names: UniqueNames) -> Assembly:
    from ._build123d import Solid

    root = Assembly(name or identifier(getattr(shape, "label", "") or "shape"), mats)

    def leaf_bodies(s: Shape, prefix: str) -> tuple[Body, ...]:
        color = _b3d_color(s)
        return tuple(Body(names(f"{prefix}_{i}" if len(s.solids()) > 1 else prefix),
                          _material_key(s, color, mats), Solid(sol.wrapped)) for i, sol in enumerate(s.solids()))

    def rec(s: Shape, into: Assembly) -> None:
        kids = list(getattr(s, "children", ()) or ())
        if not kids:
            bodies = leaf_bodies(s, s.label or "solid")
            if bodies:
                into.add(Part(names(s.label or "part"), bodies), identity(), names(f"{s.label or 'part'}_i"))
            return
        for k in kids:
            if list(getattr(k, "children", ()) or ()):
                sub = Assembly(names(k.label or "group"), mats)
                rec(k, sub)
                into.add(sub, identity(), sub.name)
            else:
                rec(k, into)

    rec(shape, root)
    if not root.instances:
        raise ParameterError("obj", type(shape).__name__, "the build123d shape holds no solids")
    return root


def _from_cq_assembly(cqa: Any, name: str | None, mats: "dict[str, Material]", names: UniqueNames) -> Assembly:
    from ._build123d import Location, Solid

    def part_of(node: Any) -> "Part | None":
        if node.obj is None:
            return None
        shapes = node.obj.vals() if hasattr(node.obj, "vals") else [node.obj]
        solids = [sol for sh in shapes for sol in sh.Solids()]
        color = node.color.toTuple() if node.color is not None else None
        key = _material_key(node, color, mats)
        bodies = tuple(Body(names(f"{node.name}_{k}" if len(solids) > 1 else node.name), key, Solid(s.wrapped))
                       for k, s in enumerate(solids))
        return Part(node.name, bodies) if bodies else None

    def rec(node: Any) -> Assembly:
        a = Assembly(names(node.name), mats)
        own = part_of(node)
        if own is not None:
            a.add(own, identity(), names(f"{node.name}_part"))
        for ch in node.children:
            leaf = part_of(ch) if not ch.children else None
            if leaf is not None:
                a.add(leaf, Location(ch.loc.wrapped), names(f"{ch.name}_i"))
            else:
                a.add(rec(ch), Location(ch.loc.wrapped), names(ch.name))
        return a

    root = rec(cqa)
    root.name = name or root.name
    if not any(True for _ in root.placements()):
        raise ParameterError("obj", "cadquery.Assembly", "the cadquery Assembly holds no solids")
    return root
