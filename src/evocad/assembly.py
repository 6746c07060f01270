"""The whole flat part as one B-rep assembly: every distinct primitive built once, placed by location.

:func:`build_assembly` turns a :class:`~evocad.layout.Layout` into an :class:`~evocad.model.Assembly`
with four groups - ``nodes``, ``bars``, ``joints`` and ``stretch`` - that the exporters and
:func:`evocad.show` accept.  Prototypes are cached on their quantized parameters, so the number of
distinct solids (and the STEP size) grows with the number of distinct primitives, not with placements.
The prototypes come from :func:`evocad.prototype_cache.cached_prototype`: read back from the on-disk cache
when an earlier run built them (``EVOCAD_CACHE=0`` switches that off).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from .errors import DesignError, ParameterError
from .model import Assembly, Part, identity, location_from_matrix, location_matrix
from .primitives import Bar, CrossNode, FoldJoint, FoldParams, LinearParams, LinearStretch, RingParams, RingStretch
from .primitives import params_from_dict
from .prototype_cache import cached_prototype

__all__ = ["build_assembly", "joint_primitive", "stretch_primitive", "assembly_placements"]


def joint_primitive(j: Any, profile) -> FoldJoint | None:
    """The :class:`FoldJoint` a layout joint's realized parameters describe (None: rigid connection)."""
    if j.primitive is None:
        return None
    return FoldJoint.from_params(FoldParams.from_dict(j.primitive), plane_rotation=j.plane_rotation,
                                 direction=j.direction, bar_length=0.0, profile=profile)


def stretch_primitive(pr: dict[str, Any], profile) -> LinearStretch | RingStretch:
    """The stretch primitive a layout joint's ``primitive`` dict describes."""
    params = params_from_dict(pr)
    if isinstance(params, LinearParams):
        return LinearStretch.from_params(params, profile)
    if isinstance(params, RingParams):
        return RingStretch.from_params(params, profile)
    raise DesignError(f"a stretch joint holds a linear or ring primitive, not {params.kind!r}")


def build_assembly(layout: Any, progress: Callable[[int, int], None] | None = None) -> Assembly:
    """Build the printable assembly of a layout (flat, as printed)."""
    if not all(hasattr(layout, a) for a in ("bodies", "joints", "profile", "name")):
        raise ParameterError("layout", layout, "a Layout (from evocad.solve_layout or Layout.from_json)")
    p = layout.profile
    root = Assembly(layout.name, dict(p.materials), meta={"layout": layout.name, "kind": layout.kind})
    groups = {k: Assembly(k, dict(p.materials)) for k in ("nodes", "bars", "joints", "stretch")}
    bodies = {b.id: b for b in layout.bodies}
    node_parts: dict[Any, Part] = {}
    bar_parts: dict[Any, Part] = {}
    total = len(layout.bodies) + len(layout.joints)
    done = 0
    arm_cache: dict[Any, CrossNode] = {}
    for b in layout.bodies:
        loc = location_from_matrix(b.flat)
        if b.kind in ("node", "elbow"):
            key = (tuple(round(a, 6) for a in b.arms), round(b.arm_length, 9))
            part = node_parts.get(key)
            if part is None:
                node = arm_cache.setdefault(key, CrossNode(arms=b.arms, arm_length=b.arm_length, profile=p))
                part = node_parts[key] = cached_prototype(node)
            groups["nodes"].add(part, loc, b.id)
        else:
            key = round(b.length, 7)
            part = bar_parts.get(key)
            if part is None:
                part = bar_parts[key] = cached_prototype(Bar(b.length, profile=p))
            groups["bars"].add(part, loc, b.id)
        done += 1
        if progress:
            progress(done, total)
    for j in layout.joints:
        a = bodies[j.a]
        base = a.flat @ j.anchor_a
        if j.kind == "fold":
            prim = joint_primitive(j, p)
            if prim is not None:
                groups["joints"].add(cached_prototype(prim), location_from_matrix(base) * prim.placement, j.id)
        elif j.kind == "stretch" and j.primitive is not None:
            prim = stretch_primitive(j.primitive, p)
            groups["stretch"].add(cached_prototype(prim), location_from_matrix(base), j.id)
        done += 1
        if progress:
            progress(done, total)
    for k, g in groups.items():
        if g.instances:
            root.add(g, identity(), k)
    return root


def assembly_placements(layout: Any, assembly: Any) -> dict[str, tuple[str, np.ndarray]]:
    """Objects of :func:`evocad.assembly.build_assembly`'s assembly to animate: ``"<group>/<instance>"``
    -> (id of the layout body that carries it, its 4x4 location in the shown tree).  Nodes and bars move
    with their own body; joint and stretch primitives with their joint's body ``a``."""
    bodies = {b.id for b in layout.bodies}
    carrier = {j.id: j.a for j in layout.joints}
    out: dict[str, tuple[str, np.ndarray]] = {}
    for g in assembly.instances:
        if not isinstance(g.item, Assembly):
            continue
        gl = location_matrix(g.location)
        for inst in g.item.instances:
            body = inst.name if inst.name in bodies else carrier.get(inst.name)
            if body is None:
                continue
            out[f"{g.name}/{inst.name}"] = (body, gl @ location_matrix(inst.location))
    return out
