"""Small exact-geometry helpers on OCP/build123d: solids along the X axis, checks and measurements.

build123d is imported by the first helper called (importing this module does not load the CAD kernel).
All lengths are millimetres.  Prototype solids are built along +X (the bar axis), centred on the axis.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from .errors import GeometryError

if TYPE_CHECKING:  # pragma: no cover
    from build123d import Location, Plane, Shape, Solid

__all__ = [
    "x_cylinder",
    "z_cylinder",
    "x_box",
    "cylinder_between",
    "fuse",
    "cut",
    "check_solid",
    "is_valid",
    "common_volume",
    "min_distance",
    "rotation_x",
    "translation",
    "revolve_face_y",
]


def _plane_x(x0: float) -> Plane:
    # local z along global +X, local x along global +Y
    from ._build123d import Plane
    return Plane(origin=(x0, 0.0, 0.0), x_dir=(0.0, 1.0, 0.0), z_dir=(1.0, 0.0, 0.0))


def x_cylinder(radius: float, x0: float, x1: float) -> Solid:
    """A solid cylinder on the X axis from ``x0`` to ``x1``."""
    from ._build123d import Solid
    if not x1 > x0:
        raise GeometryError(f"cylinder needs x1 > x0, got {x0}..{x1}")
    return Solid.make_cylinder(radius, x1 - x0, _plane_x(x0))


def z_cylinder(radius: float, z0: float, z1: float, center: tuple[float, float] = (0.0, 0.0)) -> Solid:
    """A vertical cylinder (axis +Z through ``center``) from ``z0`` to ``z1``."""
    from ._build123d import Plane, Solid
    return Solid.make_cylinder(radius, z1 - z0, Plane(origin=(center[0], center[1], z0)))


def x_box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> Solid:
    """An axis-aligned box."""
    from ._build123d import Plane, Solid
    return Solid.make_box(x1 - x0, y1 - y0, z1 - z0, Plane(origin=(x0, y0, z0)))


def cylinder_between(radius: float, p0: Sequence[float], p1: Sequence[float]) -> Solid:
    """A cylinder of ``radius`` from point ``p0`` to point ``p1``."""
    from ._build123d import Plane, Solid
    a = np.asarray(p0, float)
    b = np.asarray(p1, float)
    d = b - a
    n = float(np.linalg.norm(d))
    if n <= 0:
        raise GeometryError("cylinder_between: coincident end points")
    d /= n
    ref = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    xd = np.cross(ref, d)
    xd /= np.linalg.norm(xd)
    return Solid.make_cylinder(radius, n, Plane(origin=tuple(a), x_dir=tuple(xd), z_dir=tuple(d)))


def fuse(shapes: Sequence[Shape]) -> Solid:
    """Boolean union of solids into one clean solid (raises if the result is not a single solid)."""
    from ._build123d import Shape, Solid
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Fuse
    from OCP.TopTools import TopTools_ListOfShape
    from OCP.ShapeUpgrade import ShapeUpgrade_UnifySameDomain

    if len(shapes) == 1:
        return shapes[0]  # type: ignore[return-value]
    args = TopTools_ListOfShape()
    tools = TopTools_ListOfShape()
    args.Append(shapes[0].wrapped)
    for s in shapes[1:]:
        tools.Append(s.wrapped)
    op = BRepAlgoAPI_Fuse()
    op.SetArguments(args)
    op.SetTools(tools)
    op.SetRunParallel(False)
    op.Build()
    if not op.IsDone():
        raise GeometryError("boolean fuse failed")
    u = ShapeUpgrade_UnifySameDomain(op.Shape(), True, True, True)
    u.Build()
    res = Shape.cast(u.Shape())
    solids = res.solids()
    if len(solids) != 1:
        raise GeometryError(f"fuse gave {len(solids)} solids, expected 1")
    return solids[0]


def cut(base: Shape, tools: Sequence[Shape]) -> Solid:
    """Boolean difference ``base - tools`` as one solid."""
    from ._build123d import Shape, Solid
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut
    from OCP.TopTools import TopTools_ListOfShape

    args = TopTools_ListOfShape()
    args.Append(base.wrapped)
    tl = TopTools_ListOfShape()
    for t in tools:
        tl.Append(t.wrapped)
    op = BRepAlgoAPI_Cut()
    op.SetArguments(args)
    op.SetTools(tl)
    op.Build()
    if not op.IsDone():
        raise GeometryError("boolean cut failed")
    solids = Shape.cast(op.Shape()).solids()
    if len(solids) != 1:
        raise GeometryError(f"cut gave {len(solids)} solids, expected 1")
    return solids[0]


def is_valid(shape: Shape) -> bool:
    """BRepCheck_Analyzer validity."""
    from ._build123d import Shape
    from OCP.BRepCheck import BRepCheck_Analyzer

    return bool(BRepCheck_Analyzer(shape.wrapped).IsValid())


def check_solid(shape: Shape, name: str) -> Shape:
    """Raise :class:`GeometryError` unless ``shape`` is one valid solid of positive volume."""
    from ._build123d import Shape
    if not is_valid(shape):
        raise GeometryError(f"{name}: the kernel produced an invalid solid")
    if len(shape.solids()) != 1:
        raise GeometryError(f"{name}: expected one solid, got {len(shape.solids())}")
    v = shape.volume
    if not v > 0:
        raise GeometryError(f"{name}: non-positive volume {v}")
    return shape


def common_volume(a: Shape, b: Shape) -> float:
    """Volume (mm^3) of the intersection of two solids (0 if they only touch)."""
    from ._build123d import Shape
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common
    from OCP.BRepBndLib import BRepBndLib
    from OCP.Bnd import Bnd_Box
    from OCP.GProp import GProp_GProps
    from OCP.BRepGProp import BRepGProp

    ba, bb = Bnd_Box(), Bnd_Box()
    BRepBndLib.Add_s(a.wrapped, ba)
    BRepBndLib.Add_s(b.wrapped, bb)
    if ba.IsOut(bb):
        return 0.0
    op = BRepAlgoAPI_Common(a.wrapped, b.wrapped)
    if not op.IsDone():
        raise GeometryError("boolean common failed")
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(op.Shape(), props)
    return abs(float(props.Mass()))


def min_distance(a: Shape, b: Shape) -> float:
    """Minimum distance (mm) between two shapes (0 if they touch or overlap)."""
    from ._build123d import Shape
    from OCP.BRepExtrema import BRepExtrema_DistShapeShape

    d = BRepExtrema_DistShapeShape(a.wrapped, b.wrapped)
    if not d.IsDone():
        raise GeometryError("distance computation failed")
    return float(d.Value())


def rotation_x(angle_deg: float) -> Location:
    """Rotation about the +X axis through the origin."""
    from ._build123d import Location
    return Location((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), angle_deg)


def translation(x: float, y: float = 0.0, z: float = 0.0) -> Location:
    from ._build123d import Location
    return Location((x, y, z))


def revolve_face_y(face: Shape, center: Sequence[float], angle_rad: float) -> Solid:
    """Revolve a planar face about the axis through ``center`` along -Y by ``angle_rad``.

    Rotation about -Y turns +X toward +Z: the sense in which evocad's fold joints bend.  A negative angle
    revolves the other way (about +Y).
    """
    from ._build123d import Shape, Solid
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeRevol
    from OCP.gp import gp_Ax1, gp_Dir, gp_Pnt

    sense = -1.0 if angle_rad >= 0 else 1.0
    ax = gp_Ax1(gp_Pnt(*map(float, center)), gp_Dir(0.0, sense, 0.0))
    mk = BRepPrimAPI_MakeRevol(face.wrapped, ax, abs(float(angle_rad)), True)
    mk.Build()
    if not mk.IsDone():
        raise GeometryError("revolve failed")
    solids = Shape.cast(mk.Shape()).solids()
    if len(solids) != 1:
        raise GeometryError("revolve did not give one solid")
    return solids[0]
