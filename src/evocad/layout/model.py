"""The layout: evocad's central data model, and its JSON form (``evocad-layout`` version 1).

A layout is a graph of rigid **bodies** (grid nodes, curve elbows, bar pieces) joined by **joints**:

* ``fold`` - a disk-stopped fold joint (or its ideal, unquantized counterpart);
* ``stretch`` - a linear or ring stretching primitive inside a bar;
* ``fixed`` - a rigid connection (where no fold or stretch is needed).

Every joint goes from an anchor frame on body ``a`` (4x4, in ``a``'s frame; +X points out of ``a`` into the
joint) to an anchor frame on body ``b`` (+X points into ``b``).  At activation fraction ``f`` the poses obey::

    W_b @ anchor_b = W_a @ anchor_a @ X(f)

with ``X`` the joint's transform (see :meth:`Joint.transform`).  As printed (``f = 0``) every fold joint is
straight, so the flat poses follow from the same rule.  Each joint carries two parameter sets: the
*ideal* one (continuous, reproduces the target exactly) and the *realized* one (quantized, printable).

Units: millimetres, degrees.  The JSON keeps every number needed to rebuild the assembly and to simulate,
so :meth:`Layout.from_json` gives back an equivalent layout without the design file.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from types import GeneratorType
from typing import Any, Iterator, Literal

import numpy as np

from .._notebook import NotebookDisplay
from ..errors import DesignError, EvocadError
from ..physics import JointSet, effective_plane, joint_steps, tree_plan, walk
from ..primitives.params import PrimitiveParams, params_from_dict
from ..profile import Profile, load_profile

__all__ = ["LayoutBody", "Joint", "Issue", "Layout", "FORMAT", "VERSION"]

FORMAT = "evocad-layout"
VERSION = 1


def _m(a: Any) -> list:
    return np.asarray(a, float).round(12).tolist()




@dataclass
class LayoutBody:
    """A rigid body: ``node`` (cross, arms at ``arms`` deg), ``elbow`` (two arms) or ``bar`` (``length`` mm)."""

    id: str
    kind: Literal["node", "elbow", "bar"]
    flat: np.ndarray  # 4x4 pose as printed
    target: np.ndarray  # 4x4 ideal activated pose
    length: float = 0.0  # bars: rigid length along +X from the local origin (as printed)
    ideal_length: float | None = None  # bars: length in the ideal model (None: same as length)
    arms: tuple[float, ...] = ()  # nodes / elbows: arm directions (deg, in the local XY plane)
    arm_length: float = 0.0
    grid_index: tuple[int, int] | None = None  # nodes: (i, j)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"id": self.id, "kind": self.kind, "flat": _m(self.flat), "target": _m(self.target)}
        if self.kind == "bar":
            d["length_mm"] = self.length
            if self.ideal_length is not None:
                d["ideal_length_mm"] = self.ideal_length
        else:
            d["arms_deg"] = list(self.arms)
            d["arm_length_mm"] = self.arm_length
        if self.grid_index is not None:
            d["grid_index"] = list(self.grid_index)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "LayoutBody":
        return cls(
            id=d["id"], kind=d["kind"], flat=np.array(d["flat"], float), target=np.array(d["target"], float),
            length=float(d.get("length_mm", 0.0)),
            ideal_length=float(d["ideal_length_mm"]) if "ideal_length_mm" in d else None, arms=tuple(float(a) for a in d.get("arms_deg", ())),
            arm_length=float(d.get("arm_length_mm", 0.0)),
            grid_index=tuple(d["grid_index"]) if d.get("grid_index") is not None else None,  # type: ignore[arg-type]
        )


@dataclass
class Joint:
    """A joint between two bodies (see the module docs).

    Fold joints: ``fold_required`` / ``fold_realized`` (deg, >= 0, toward the joint's fold normal),
    ``plane_rotation`` (deg) and ``direction`` as for :class:`~evocad.primitives.FoldJoint`; ``ideal`` and
    ``primitive`` hold the kinematic parameters (gap, stopper diameter, calibrated offset, mm).
    Stretch joints: ``extension_required`` / ``extension_realized`` (mm) and the primitive's parameters.
    """

    id: str
    kind: Literal["fold", "stretch", "fixed"]
    a: str
    b: str
    anchor_a: np.ndarray
    anchor_b: np.ndarray
    anchor_a_ideal: np.ndarray | None = None  # anchors in the ideal model (ideal bar lengths, bar twist)
    anchor_b_ideal: np.ndarray | None = None
    fold_required: float = 0.0
    fold_realized: float = 0.0
    fold_printed: float = 0.0  # signed fold as printed (deg toward the stops; 0 = straight)
    plane_rotation: float = 0.0
    direction: int = 1
    ideal: dict[str, float] = field(default_factory=dict)  # gap_mm, diameter_mm, offset_mm (+ plane_rotation_deg once corrected)
    primitive: dict[str, Any] | None = None  # realized primitive parameters (FoldJoint / LinearStretch / RingStretch)
    extension_required: float = 0.0
    extension_realized: float = 0.0
    printed_length: float = 0.0  # realized length along X as printed (mm)
    ideal_length: float = 0.0  # ideal (unquantized) length along X as printed (mm)
    calibrated: bool = True
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def params(self) -> "PrimitiveParams | None":
        """The realized primitive's typed parameters (None: none, or a rigid connection)."""
        return None if self.primitive is None else params_from_dict(self.primitive)

    # ---- kinematics (all of it in :mod:`evocad.physics`) ---------------------------------------------

    def kinematic_row(self, which: Literal["realized", "ideal"] = "realized") -> dict[str, Any]:
        """This joint's parameters for :class:`evocad.physics.JointSet` (a fold replaced by a rigid
        connection, and a ``fixed`` joint, are ``fixed``)."""
        if self.kind == "stretch":
            if which == "realized":
                return {"kind": "stretch", "length": self.printed_length, "extension": self.extension_realized}
            return {"kind": "stretch", "length": self.ideal_length, "extension": self.extension_required}
        if self.kind != "fold":
            return {"kind": "fixed"}
        if which == "realized":
            if self.primitive is None:  # replaced by a rigid connection
                return {"kind": "fixed"}
            gap, off, fold = self.primitive["gap_mm"], self.primitive["offset_mm"], self.fold_realized
        else:
            gap, off, fold = self.ideal["gap_mm"], self.ideal["offset_mm"], self.fold_required
        psi = self.psi_eff
        if which == "ideal" and "plane_rotation_deg" in self.ideal:  # the correction turned the printed plane
            psi = float(effective_plane(self.ideal["plane_rotation_deg"], self.direction))
        return {"kind": "fold", "gap": gap, "offset": off, "psi": psi, "fold_printed": self.fold_printed,
                "fold_final": fold}

    def transform(self, fraction: float, profile: Profile, which: Literal["realized", "ideal"] = "realized") -> np.ndarray:
        """``X(f)``: anchor_a frame -> anchor_b frame at activation fraction ``f`` (4x4)."""
        return joint_set([self], profile, which).transforms(fraction)[0]

    @property
    def psi_eff(self) -> float:
        return float(effective_plane(self.plane_rotation, self.direction))

    def vertex_distance(self, profile: Profile, which: Literal["realized", "ideal"] = "realized",
                        fraction: float = 1.0) -> float:
        """Flange face to virtual vertex (mm) at activation ``fraction`` (fold joints; 0 otherwise)."""
        return float(joint_set([self], profile, which).vertex_distances(fraction)[0])

    # ---- JSON --------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"id": self.id, "kind": self.kind, "a": self.a, "b": self.b,
                             "anchor_a": _m(self.anchor_a), "anchor_b": _m(self.anchor_b)}
        if self.anchor_a_ideal is not None:
            d["anchor_a_ideal"] = _m(self.anchor_a_ideal)
        if self.anchor_b_ideal is not None:
            d["anchor_b_ideal"] = _m(self.anchor_b_ideal)
        if self.kind == "fold":
            d.update({
                "fold_required_deg": self.fold_required, "fold_realized_deg": self.fold_realized,
                "fold_printed_deg": self.fold_printed,
                "fold_residual_deg": self.fold_realized - self.fold_required,
                "angle_between_bars_deg": 180.0 - self.fold_realized,
                "plane_rotation_deg": self.plane_rotation, "direction": self.direction,
                "calibrated": self.calibrated, "ideal": dict(self.ideal),
            })
        if self.kind == "stretch":
            d.update({"extension_required_mm": self.extension_required, "extension_realized_mm": self.extension_realized,
                      "extension_residual_mm": self.extension_realized - self.extension_required})
        d["printed_length_mm"] = self.printed_length
        d["ideal_length_mm"] = self.ideal_length
        d["primitive"] = self.primitive
        if self.meta:
            d["meta"] = self.meta
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Joint":
        return cls(
            id=d["id"], kind=d["kind"], a=d["a"], b=d["b"], anchor_a=np.array(d["anchor_a"], float),
            anchor_b=np.array(d["anchor_b"], float),
            anchor_a_ideal=np.array(d["anchor_a_ideal"], float) if "anchor_a_ideal" in d else None,
            anchor_b_ideal=np.array(d["anchor_b_ideal"], float) if "anchor_b_ideal" in d else None,
            fold_required=float(d.get("fold_required_deg", 0.0)), fold_realized=float(d.get("fold_realized_deg", 0.0)),
            fold_printed=float(d.get("fold_printed_deg", 0.0)),
            plane_rotation=float(d.get("plane_rotation_deg", 0.0)), direction=int(d.get("direction", 1)),
            ideal={k: float(v) for k, v in d.get("ideal", {}).items()}, primitive=d.get("primitive"),
            extension_required=float(d.get("extension_required_mm", 0.0)),
            extension_realized=float(d.get("extension_realized_mm", 0.0)),
            printed_length=float(d.get("printed_length_mm", 0.0)), ideal_length=float(d.get("ideal_length_mm", 0.0)),
            calibrated=bool(d.get("calibrated", True)), meta=dict(d.get("meta", {})),
        )


@dataclass
class Issue:
    """A problem found by the solver, tied to an element id."""

    severity: Literal["infeasible", "uncalibrated", "warning"]
    element: str
    kind: str
    message: str
    value: float | None = None

    def __str__(self) -> str:
        return f"{self.element}: {self.message}"

    def to_dict(self) -> dict[str, Any]:
        return {"severity": self.severity, "element": self.element, "kind": self.kind, "message": self.message,
                "value": self.value}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Issue":
        return cls(d["severity"], d["element"], d["kind"], d["message"], d.get("value"))


@dataclass
class Layout(NotebookDisplay):
    """A solved layout (see the module docs).  ``kind`` is ``"grid"`` or ``"curve"``."""

    name: str
    kind: Literal["grid", "curve"]
    method: str
    profile: Profile
    bodies: list[LayoutBody]
    joints: list[Joint]
    issues: list[Issue] = field(default_factory=list)
    target_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # what the shape is measured against
    point_bodies: list[str] = field(default_factory=list)  # body per target point (grid: nodes)
    design: dict[str, Any] = field(default_factory=dict)
    predicted: dict[str, Any] = field(default_factory=dict)
    alignment: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._index = {b.id: i for i, b in enumerate(self.bodies)}
        if len(self._index) != len(self.bodies):
            raise DesignError("layout has duplicate body ids")

    # ---- lookups -----------------------------------------------------------------------------------

    def body(self, id_: str) -> LayoutBody:
        return self.bodies[self._index[id_]]

    def body_index(self, id_: str) -> int:
        return self._index[id_]

    @property
    def infeasible(self) -> list[Issue]:
        return [i for i in self.issues if i.severity == "infeasible"]

    @property
    def uncalibrated(self) -> list[str]:
        return [j.id for j in self.joints if j.kind == "fold" and j.primitive is not None and not j.calibrated]

    def counts(self) -> dict[str, int]:
        """Primitive counts by kind (what the report's ``primitives`` holds)."""
        c = {"fold": 0, "linear": 0, "ring": 0, "rigid_connection": 0, "bar": 0, "node": 0, "elbow": 0}
        for j in self.joints:
            if j.kind == "fold":
                if j.primitive is None:
                    c["rigid_connection"] += 1
                else:
                    c["fold"] += 1
            elif j.kind == "stretch" and j.primitive is not None:
                c[j.primitive["kind"]] += 1
        for b in self.bodies:
            c[b.kind] += 1
        return c

    # ---- forward kinematics -------------------------------------------------------------------------

    def pose(self, fraction: float = 1.0, which: Literal["realized", "ideal"] = "realized",
             root: str | None = None, root_pose: np.ndarray | None = None,
             order: list[str] | None = None) -> dict[str, np.ndarray]:
        """Body poses (4x4) by forward kinematics over a spanning tree of the joint graph.

        The root body (default: the layout's ``meta['root']``) keeps ``root_pose`` (default: its ideal
        target pose at f = 1, its flat pose at f = 0).  ``order`` lists joint ids in traversal order
        (default ``meta['tree']``, a breadth-first comb from the centre).
        """
        root = root or self.meta.get("root") or self.bodies[0].id
        rb = self.body(root)
        if root_pose is None:
            root_pose = rb.flat if fraction == 0.0 else rb.target
        ideal = which == "ideal"
        plan = self.tree_plan(root, order)
        anchor_a = np.array([j.anchor_a_ideal if (ideal and j.anchor_a_ideal is not None) else j.anchor_a
                             for j in self.joints]).reshape(-1, 4, 4)
        anchor_b = np.array([j.anchor_b_ideal if (ideal and j.anchor_b_ideal is not None) else j.anchor_b
                             for j in self.joints]).reshape(-1, 4, 4)
        x = self.joint_set(which).transforms(fraction)
        poses = walk(plan, joint_steps(anchor_a, anchor_b, x), np.asarray(root_pose, float))
        return {self.bodies[i].id: poses[i] for i in plan.placed}

    def joint_set(self, which: Literal["realized", "ideal"] = "realized") -> JointSet:
        """Every joint's kinematic parameters as arrays (for vectorized ``X(f)``)."""
        return joint_set(self.joints, self.profile, which)

    def tree_plan(self, root: str | None = None, order: list[str] | None = None):
        """The forward-kinematics traversal (:func:`evocad.physics.tree_plan`) from ``root`` (default
        ``meta['root']``) in ``order`` (joint ids; default ``meta['tree']``)."""
        root = root or self.meta.get("root") or self.bodies[0].id
        jidx = {j.id: k for k, j in enumerate(self.joints)}
        seq = [jidx[k] for k in (order or self.meta.get("tree") or [])]
        return tree_plan([self._index[j.a] for j in self.joints], [self._index[j.b] for j in self.joints],
                         self._index[root], len(self.bodies), seq)

    def points(self, poses: dict[str, np.ndarray], which: Literal["realized", "ideal"] = "realized") -> np.ndarray:
        """The layout's measured points (grid: node centres; curve: vertices) from body poses."""
        if self.kind == "grid":
            return np.array([poses[b][:3, 3] for b in self.point_bodies])
        return curve_vertices(self, poses, which)

    # ---- JSON --------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, GeneratorType) else v for k, v in self._fields().items()}

    def _fields(self) -> dict[str, Any]:
        """:meth:`to_dict`, its lists of bodies, joints and issues as generators of their elements' dicts."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "name": self.name,
            "kind": self.kind,
            "method": self.method,
            "units": {"length": "mm", "angle": "deg", "time": "min"},
            "profile": {"name": self.profile.name, "source": self.profile.source},
            "design": self.design,
            "summary": {
                "primitives": self.counts(),
                "infeasible": sorted({i.element for i in self.infeasible}),
                "uncalibrated": self.uncalibrated,
            },
            "alignment": self.alignment,
            "predicted": self.predicted,
            "meta": self.meta,
            "target_points": _m(self.target_points),
            "point_bodies": list(self.point_bodies),
            "bodies": (b.to_dict() for b in self.bodies),
            "joints": (j.to_dict() for j in self.joints),
            "issues": (i.to_dict() for i in self.issues),
        }

    def to_json(self, indent: int | None = None) -> str:
        """The documented JSON form (see docs/layout-format.md), compact by default: an ``indent`` makes
        :mod:`json` fall back to its pure-Python encoder (8x slower on a 30x30 grid's 10 MiB layout)."""
        if indent is None:
            return "".join(self.json_pieces())
        return json.dumps(self.to_dict(), indent=indent, default=_json_default) + "\n"

    def json_pieces(self) -> Iterator[str]:
        """:meth:`to_json` (compact) in pieces, a body, joint or issue at a time, for writing without the
        whole text or its dict (30x30 grid: 7.5 MiB of text, 12 MiB of dicts)."""
        enc = functools.partial(json.dumps, separators=(",", ":"), default=_json_default)
        for k, (key, value) in enumerate(self._fields().items()):
            yield ("," if k else "{") + enc(key) + ":"
            if isinstance(value, GeneratorType):
                yield "["
                yield from (("," if i else "") + enc(item) for i, item in enumerate(value))
                yield "]"
            else:
                yield enc(value)
        yield "}\n"

    @classmethod
    def from_json(cls, text: "str | bytes | dict[str, Any]", profile: "Profile | str | None" = None) -> "Layout":
        """Read a layout written by :meth:`to_json` (raises :class:`DesignError` on anything else)."""
        try:
            d = text if isinstance(text, dict) else json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DesignError(f"not a layout JSON file: {exc}") from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise DesignError(f"not an evocad layout (format must be {FORMAT!r})")
        if d.get("version") != VERSION:
            raise DesignError(f"unsupported layout version {d.get('version')!r}; this evocad reads version {VERSION}")
        prof = _layout_profile(d, profile)
        try:
            return cls(
                name=d["name"], kind=d["kind"], method=d["method"], profile=prof,
                bodies=[LayoutBody.from_dict(b) for b in d["bodies"]],
                joints=[Joint.from_dict(j) for j in d["joints"]],
                issues=[Issue.from_dict(i) for i in d.get("issues", [])],
                target_points=np.array(d.get("target_points", []), float).reshape(-1, 3),
                point_bodies=list(d.get("point_bodies", [])), design=d.get("design", {}),
                predicted=d.get("predicted", {}), alignment=d.get("alignment", {}), meta=d.get("meta", {}),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DesignError(f"malformed layout JSON: {type(exc).__name__}: {exc}") from None


def joint_set(joints: "list[Joint]", profile: Profile, which: Literal["realized", "ideal"] = "realized") -> JointSet:
    """The kinematic parameters of ``joints`` (:class:`evocad.physics.JointSet`)."""
    f = profile.fold
    return JointSet.from_rows([j.kinematic_row(which) for j in joints], f.stopper_thickness, f.gaps)


def _layout_profile(d: dict[str, Any], profile: "Profile | str | None") -> Profile:
    """The profile a layout names (its source file, else its bundled name), or the one passed in.

    A profile that fails to load is an error naming it; nothing silently stands in for it.
    """
    if profile is not None:
        return load_profile(profile)
    ref = d.get("profile")
    if not isinstance(ref, dict) or not isinstance(ref.get("name"), str):
        raise DesignError("malformed layout JSON: 'profile' must be a table with a 'name'")
    name, source = ref["name"], ref.get("source")
    if source:
        try:
            return load_profile(source)
        except EvocadError as exc:
            raise DesignError(
                f"layout profile {name!r} from {source!r} fails to load ({exc}); pass profile= to read the "
                "layout with another profile") from None
    try:
        return load_profile(name)
    except EvocadError as exc:
        raise DesignError(f"layout profile {name!r} fails to load ({exc}); pass profile= to choose one") from None


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def curve_vertices(layout: Layout, poses: dict[str, np.ndarray], which: str = "realized") -> np.ndarray:
    """Vertices of a curve layout: its two free ends and, at each vertex group, the midpoint of the
    closest points of the incoming and outgoing bar axes (their intersection for planar curves)."""
    bars = layout.meta["bar_chain"]  # ordered list of lists of bar-piece body ids
    pts = []
    first = bars[0][0]
    pts.append(poses[first][:3, 3])
    def blen(b: LayoutBody) -> float:
        return b.ideal_length if (which == "ideal" and b.ideal_length is not None) else b.length

    for k in range(len(bars) - 1):
        last_in = layout.body(bars[k][-1])
        pin = poses[last_in.id]
        p0 = pin[:3, 3] + pin[:3, 0] * blen(last_in)
        d0 = pin[:3, 0]
        pout = poses[bars[k + 1][0]]
        p1 = pout[:3, 3]
        d1 = pout[:3, 0]
        pts.append(_closest_mid(p0, d0, p1, d1))
    last = layout.body(bars[-1][-1])
    pl = poses[last.id]
    pts.append(pl[:3, 3] + pl[:3, 0] * blen(last))
    return np.array(pts)


def _closest_mid(p0: np.ndarray, d0: np.ndarray, p1: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Midpoint of the closest points of lines p0 + s d0 and p1 + t d1 (p0 if parallel)."""
    w = p0 - p1
    a, b, c = d0 @ d0, d0 @ d1, d1 @ d1
    d, e = d0 @ w, d1 @ w
    den = a * c - b * b
    if den < 1e-14:
        return (p0 + p1) / 2
    s = (b * e - c * d) / den
    t = (a * e - b * d) / den
    return ((p0 + s * d0) + (p1 + t * d1)) / 2
