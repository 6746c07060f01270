"""A layout compiled into rigid bodies and elastic elements (mm, rad, N, N mm).

Every layout body (node, elbow, bar piece) is a rigid body; every joint an elastic element between body
``a`` (frame ``pose_a @ anchor_a``) and body ``b`` (``pose_b @ anchor_b``).  Its strain is the relative
transform against the element's natural transform, measured at the element's mid frame ``M`` (rotation
vector + translation, components in ``M``):

* ``fold`` (a disk-stopped fold joint): a one-parameter family ``X(q)`` of arc-hinge transforms (the
  primitive's own kinematics; ``q`` the fold, rad).  For the current relative rotation the family member
  ``q*`` with the same hinge rotation is taken, the strain ``e`` is measured against ``X(q*)`` at its mid
  gap frame ``M(q*)``, and ``q_eff = q* - e_y`` is the hinge coordinate.  Energy
  ``1/2 k_h (q_eff - q_nat(f))^2 + 1/2 sum_{i != y} k_i e_i^2`` plus the stop, a unilateral contact
  ``q_eff <= q_stop`` (no penetration, no tension);
* ``linear`` / ``ring`` (stretch primitives) and ``rigid`` (a rigid connection): natural transform
  ``X(f)`` (translation by the natural length), energy ``1/2 sum k_i e_i^2`` at mid length.

Stiffnesses come from :mod:`evocad.physics.elements`, natural shapes from :mod:`evocad.physics.swelling`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ...physics.elements import (LayeredStrip, arc_axial_compliance, arc_chord, segment_compliance,
                                stack_compliance)
from ...physics.frames import rx, rx4, tx4
from ...physics.joints import fold_end_transform, fold_transform
from ...physics.swelling import mechanics_settings, swelling

__all__ = ["MechanicsModel", "fold_family", "FoldFrames"]


def fold_family(gap, diameter, offset, thickness, gaps, psi_deg, q_rad) -> tuple[np.ndarray, np.ndarray]:
    """``X(q)`` (anchor a -> anchor b) and the mid frame ``M(q)`` (anchor a -> middle of the central gap,
    axes: x along the strip, y the hinge axis, z toward the stoppers' contact side) of fold joints."""
    g = np.asarray(gap, float)
    q = np.degrees(np.asarray(q_rad, float))
    X = fold_transform(g, offset, thickness, gaps, q, psi_deg)
    j = gaps // 2
    half = fold_end_transform(g / 2, offset, thickness, 1, q / (2 * gaps))
    mid = half @ tx4(thickness + g / 2)
    if j:
        pre = fold_end_transform(g, offset, thickness, j, q * j / gaps) @ tx4(j * (g + thickness))
        mid = pre @ mid
    M = rx4(-np.asarray(psi_deg, float)) @ mid
    return X, M


class _Planar:
    """Planar rigid transforms in the prototype's XZ plane (rotation ``a`` rad about -Y: +X toward +Z, then
    translation ``(x, 0, z)`` mm), vectorized, with their derivatives ``da``, ``dx``, ``dz`` along one
    parameter (forward-mode: every operation carries the derivative)."""

    __slots__ = ("a", "x", "z", "da", "dx", "dz")

    def __init__(self, a, x, z, da, dx, dz):
        self.a, self.x, self.z, self.da, self.dx, self.dz = a, x, z, da, dx, dz

    def then(self, o: "_Planar") -> "_Planar":
        """``self @ o``."""
        c, s = np.cos(self.a), np.sin(self.a)
        rx_, rz_ = c * o.x - s * o.z, s * o.x + c * o.z  # R(a) p_o
        drx = -rz_ * self.da + c * o.dx - s * o.dz
        drz = rx_ * self.da + s * o.dx + c * o.dz
        return _Planar(self.a + o.a, self.x + rx_, self.z + rz_, self.da + o.da, self.dx + drx, self.dz + drz)

    def then_x(self, length) -> "_Planar":
        """``self @ Trans(length, 0, 0)`` (``length`` independent of the parameter)."""
        c, s = np.cos(self.a), np.sin(self.a)
        return _Planar(self.a, self.x + c * length, self.z + s * length, self.da,
                       self.dx - s * length * self.da, self.dz + c * length * self.da)

    def inverse(self) -> "_Planar":
        c, s = np.cos(self.a), np.sin(self.a)
        # R(-a) p = (c x + s z, -s x + c z)
        ix, iz = -(c * self.x + s * self.z), -(-s * self.x + c * self.z)
        dix = -(c * self.dx + s * self.dz) + iz * self.da
        diz = -(-s * self.dx + c * self.dz) - ix * self.da
        return _Planar(-self.a, ix, iz, -self.da, dix, diz)

    def matrices(self) -> np.ndarray:
        """(..., 4, 4)."""
        c, s = np.cos(self.a), np.sin(self.a)
        out = np.zeros(np.shape(self.a) + (4, 4))
        out[..., 0, 0], out[..., 0, 2], out[..., 2, 0], out[..., 2, 2] = c, -s, s, c
        out[..., 1, 1] = out[..., 3, 3] = 1.0
        out[..., 0, 3], out[..., 2, 3] = self.x, self.z
        return out

    def twist(self) -> tuple[np.ndarray, np.ndarray]:
        """Body-frame twist ``T^-1 dT`` per unit parameter: (omega (..., 3), v (..., 3))."""
        c, s = np.cos(self.a), np.sin(self.a)
        zero = np.zeros_like(self.a)
        w = np.stack([zero, -self.da, zero], -1)
        v = np.stack([c * self.dx + s * self.dz, zero, -s * self.dx + c * self.dz], -1)
        return w, v


def _gap_planar(start, width, offset, theta, dtheta) -> _Planar:
    """One bending gap of the arc hinge (:func:`evocad.physics.joints.fold_segment_transforms`):
    ``Trans(s, 0, delta) . Arc(width, theta) . Trans(-(s + width), 0, -delta)``, ``d theta / d q = dtheta``."""
    c, s = np.cos(theta), np.sin(theta)
    small = np.abs(theta) < 1e-3
    if small.any():  # series below 1e-3 rad (the closed forms cancel)
        th = np.where(small, 1.0, theta)
        t2 = theta * theta
        ax = np.where(small, width * (1 - t2 / 6 + t2 * t2 / 120), width * s / th)
        az = np.where(small, width * theta * (0.5 - t2 / 24), width * (1 - c) / th)
        dax = np.where(small, width * theta * (-1 / 3 + t2 / 30), width * (th * c - s) / th**2)
        daz = np.where(small, width * (0.5 - t2 / 8), width * (th * s - (1 - c)) / th**2)
    else:
        w_th = width / theta
        ax, az = w_th * s, w_th * (1 - c)
        dax, daz = w_th * (c - s / theta), w_th * (s - (1 - c) / theta)
    px, pz = -(start + width), -offset
    x = start + c * px - s * pz + ax
    z = offset + s * px + c * pz + az
    dx = (-s * px - c * pz + dax) * dtheta
    dz = (c * px - s * pz + daz) * dtheta
    return _Planar(theta, x, z, np.broadcast_to(dtheta, np.shape(theta)), dx, dz)


def _gaps_planar(gap, offset, thickness: float, count: int, theta, dtheta) -> _Planar:
    """The first ``count`` gaps of a fold joint, each bent by ``theta``."""
    out = None
    for j in range(count):
        t = _gap_planar(thickness + j * (gap + thickness), gap, offset, theta, dtheta)
        out = t if out is None else out.then(t)
    return out


class FoldFrames:
    """The fold elements' mid frames along their family, in closed form (the planar arc-hinge chain,
    no 4x4 products): for hinge coordinates ``q`` (rad) the element frames ``Ca = anchor_a @ M(q)`` and
    ``Cb = anchor_b @ X(q)^-1 @ M(q)`` (:func:`fold_family`) and their body twists ``C^-1 dC/dq``."""

    def __init__(self, model: "MechanicsModel"):
        m = model
        self.gap, self.off, self.thick, self.gaps = m.gap, m.off, m.thick, m.gaps
        length = (m.gaps + 1) * m.thick + m.gaps * m.gap
        turn = rx4(-np.asarray(m.psi, float))
        self.Ga = m.Aa_f @ turn
        self.Gb = m.Ab_f @ tx4(-length) @ turn

    def at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """``(Ca, Cb, (omega_a, v_a, omega_b, v_b))`` at hinge coordinates ``q`` (rad)."""
        K, g, off, d = self.gaps, self.gap, self.off, self.thick
        q = np.asarray(q, float)
        end = _gaps_planar(g, off, d, K, q / K, 1.0 / K)
        mid = _gap_planar(d, g / 2, off, q / (2 * K), 0.5 / K).then_x(d + g / 2)
        j = K // 2
        if j:
            mid = _gaps_planar(g, off, d, j, q / K, 1.0 / K).then_x(j * (g + d)).then(mid)
        nb = end.inverse().then(mid)
        wa, va = mid.twist()
        wb, vb = nb.twist()
        return self.Ga @ mid.matrices(), self.Gb @ nb.matrices(), (wa, va, wb, vb)


def _remember(store: dict, key: Any, compute: Callable[[], Any], size: int = 4) -> Any:
    """``store[key]``, computed by ``compute()`` on a miss; the oldest entry goes beyond ``size``."""
    hit = store.get(key)
    if hit is None:
        hit = compute()
        if len(store) >= size:
            store.pop(next(iter(store)))
        store[key] = hit
    return hit


@dataclass
class ElementState:
    """Per-element data at one activation fraction."""

    fraction: float
    q_nat: np.ndarray  # (nf,) natural fold (rad) of the fold elements
    k_hinge: np.ndarray  # (nf,) N mm / rad
    k_fold: np.ndarray  # (nf, 6) off-hinge stiffnesses of the fold elements (y entry unused)
    Ca: np.ndarray  # (ns, 4, 4) anchor_a @ M of the other elements
    Cb: np.ndarray  # (ns, 4, 4) anchor_b @ X^-1 @ M
    k_other: np.ndarray  # (ns, 6)
    X_other: np.ndarray  # (ns, 4, 4) natural transforms


class MechanicsModel:
    """The bodies and elements of a layout (see the module docs); ``profile`` overrides the layout's.

    ``stiffness_scale`` (for studies and limit checks) multiplies fold stiffness components:
    ``{"fold_torsion": s}`` the torsion about the strip, ``{"fold_off_hinge": s}`` every component but the
    hinge."""

    def __init__(self, layout: Any, profile: Any = None, stiffness_scale: dict[str, float] | None = None):
        from ...errors import ParameterError

        scale = dict(stiffness_scale or {})
        for key, v in scale.items():
            if key not in ("fold_torsion", "fold_off_hinge"):
                raise ParameterError("stiffness_scale", key, "keys must be 'fold_torsion' or 'fold_off_hinge'")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"stiffness_scale[{key!r}]", v, "must be a finite number > 0")
        self.stiffness_scale = scale
        self.layout = layout
        self.profile = p = profile if profile is not None else layout.profile
        self.swelling = swelling(p)
        self.overdrive = mechanics_settings(p)["fold_overdrive"]
        self.index = {b.id: i for i, b in enumerate(layout.bodies)}
        self.n = len(layout.bodies)
        self.root = self.index[layout.meta.get("root") or layout.bodies[0].id]
        J = layout.joints
        # a fold joint printed with no gap between its stoppers (a print error fused it) is rigid
        fold = [k for k, j in enumerate(J) if j.kind == "fold" and j.primitive is not None
                and j.primitive.get("gap_mm", 1.0) > 0.0]
        is_fold = set(fold)
        other = [k for k in range(len(J)) if k not in is_fold]
        self.fold_ids, self.other_ids = np.array(fold, int), np.array(other, int)
        self.kind = np.array(["fold" if k in is_fold else self._other_kind(J[k]) for k in range(len(J))])
        ia = np.array([self.index[j.a] for j in J], int)
        ib = np.array([self.index[j.b] for j in J], int)
        Aa = np.array([j.anchor_a for j in J]).reshape(-1, 4, 4)
        Ab = np.array([j.anchor_b for j in J]).reshape(-1, 4, 4)
        self.ia_f, self.ib_f, self.Aa_f, self.Ab_f = ia[fold], ib[fold], Aa[fold], Ab[fold]
        self.ia_o, self.ib_o, self.Aa_o, self.Ab_o = ia[other], ib[other], Aa[other], Ab[other]
        f = p.fold
        self.gaps, self.thick = f.gaps, f.stopper_thickness
        pr = [J[k].primitive for k in fold]
        self.gap = np.array([x["gap_mm"] for x in pr], float)
        self.dia = np.array([x["stopper_diameter_mm"] for x in pr], float)
        self.off = np.array([x["offset_mm"] for x in pr], float)
        self.psi = np.array([J[k].psi_eff for k in fold], float)
        self.hinge_rx = rx(self.psi)  # Rx(psi) per fold element (3x3): its hinge axis in the anchor frame
        self.q0 = np.radians([J[k].fold_printed for k in fold])
        self.q_stop = np.radians([J[k].fold_realized for k in fold])
        # stopper levers (primitives.lever) move the contact out to the lever tip: max(D/2, lever) - offset
        self.contact_radius = np.maximum(self.dia / 2, [x.get("lever_mm", 0.0) for x in pr]) - self.off
        # the hinge strip's geometry: the profile's calibration joint's
        self.strip = (f.strip_width, f.strip_rigid, f.strip_expanding)
        self._other = [J[k] for k in other]
        self.fold_frames = FoldFrames(self)
        self._states: dict[float, ElementState] = {}
        self._tree: dict[tuple[float, bytes], np.ndarray] = {}
        self._walk: tuple[np.ndarray, np.ndarray, list[tuple[int, int, int, bool]], np.ndarray] | None = None

    @staticmethod
    def _other_kind(j: Any) -> str:
        if j.kind == "stretch" and j.primitive is not None:
            return str(j.primitive["kind"])
        return "rigid"

    # ---- natural shapes and stiffnesses --------------------------------------------------------------

    def _fold_section(self, f: float) -> LayeredStrip:
        w, tr, te = self.strip
        sw = self.swelling
        return LayeredStrip(w, [(-tr / 2, tr / 2, sw.e_rigid, sw.nu_rigid),
                                (-tr / 2 - te, -tr / 2, sw.modulus(f), sw.nu_expanding)])

    def fold_drive(self, f: float) -> tuple[np.ndarray, np.ndarray]:
        """Natural (stop-free) fold (rad) at ``f`` and the free-bilayer (Timoshenko) part of it."""
        w, tr, te = self.strip
        timo = self.gaps * self.gap * self.swelling.bilayer_curvature(te, tr, f)
        calibrated = f * (1.0 + self.overdrive) * (self.q_stop - self.q0)
        return self.q0 + np.maximum(timo, calibrated), timo

    def state(self, f: float) -> ElementState:
        """Element data at activation fraction ``f`` (0 printed .. 1 fully activated); the last few are
        cached (an activation path asks for each state several times)."""
        hit = _remember(self._states, float(f), lambda: self._state(float(f)))
        return ElementState(hit.fraction, *(a.copy() for a in (hit.q_nat, hit.k_hinge, hit.k_fold, hit.Ca, hit.Cb,
                                                               hit.k_other, hit.X_other)))

    def _state(self, f: float) -> ElementState:
        sec = self._fold_section(f)
        L = self.gaps * self.gap
        c = segment_compliance(L, sec.ea, sec.ei_y, sec.ei_z, sec.gj, sec.ga, sec.ga)
        k_fold = 1.0 / c
        k_fold[..., 0] *= self.stiffness_scale.get("fold_torsion", 1.0)
        k_fold[..., [0, 2, 3, 4, 5]] *= self.stiffness_scale.get("fold_off_hinge", 1.0)
        q_nat, _ = self.fold_drive(f)
        k_h = sec.ei_y / L
        n = len(self._other)
        length = np.zeros(n)
        comp = np.zeros((n, 6))
        sw = self.swelling
        p = self.profile
        seen: dict[tuple, tuple[float, np.ndarray]] = {}  # elements of the same primitive share the numbers
        for i, j in enumerate(self._other):
            key = _element_key(j)
            hit = seen.get(key)
            if hit is None:
                hit = seen[key] = self._other_element(j, f, sw, p)
            length[i], comp[i] = hit
        X = tx4(length)
        M = tx4(length / 2)
        Ca = self.Aa_o @ M
        Cb = self.Ab_o @ np.linalg.inv(X) @ M
        return ElementState(f, q_nat, np.broadcast_to(k_h, q_nat.shape).astype(float), k_fold, Ca, Cb, 1.0 / comp, X)

    def _other_element(self, j: Any, f: float, sw: Any, p: Any) -> tuple[float, np.ndarray]:
        """Natural length (mm) and mid-frame compliances of a stretch primitive or rigid connection."""
        pr = j.primitive
        if j.kind == "stretch" and pr is not None and pr["kind"] == "linear":
            n = pr["layers"]
            t = p.linear.layer_dry * sw.constrained_thickness_ratio(f)
            length = n * t + (n + 1) * pr["rigid_thickness_mm"]
            comp = stack_compliance(n, t, pr["rigid_thickness_mm"], pr["diameter_mm"], sw.modulus(f), sw.nu_expanding,
                                    sw.e_rigid, sw.nu_rigid)
            return float(length), comp
        if j.kind == "stretch" and pr is not None and pr["kind"] == "ring":
            return ring_element(pr["radius_mm"], pr["t_expanding_mm"], pr["t_rigid_mm"], pr["height_mm"], f, sw,
                                ring_neck(p, pr["t_expanding_mm"] + pr["t_rigid_mm"]))
        # a rigid connection (or a stretch without primitive): a piece of the rigid bar, >= a bar radius long
        r = p.bar.diameter / 2
        length = max(float(j.printed_length), r)
        natural = float(j.printed_length + f * j.extension_realized) if j.kind == "stretch" else 0.0
        sec = LayeredStrip(p.bar.diameter * math.pi / 4, [(-r, r, sw.e_rigid, sw.nu_rigid)])
        comp = segment_compliance(length, sec.ea, sec.ei_y, sec.ei_y, sec.gj, sec.ga, sec.ga)
        return natural, comp

    # ---- kinematic guess -------------------------------------------------------------------------------

    def tree_poses(self, f: float, root_pose: np.ndarray | None = None) -> np.ndarray:
        """Poses (n, 4, 4) by forward kinematics over a spanning tree with every fold at
        ``min(natural, stop)`` and every other element at its natural length (a chain's exact answer; for
        grids only a starting guess).  The last few are cached (a copy is returned)."""
        root = self.layout.bodies[self.root].flat if root_pose is None else root_pose
        key = (float(f), np.asarray(root, float).tobytes())
        return _remember(self._tree, key, lambda: self._tree_poses(float(f), np.asarray(root, float))).copy()

    def _tree_poses(self, f: float, root_pose: np.ndarray) -> np.ndarray:
        st = self.state(f)
        X = np.broadcast_to(np.eye(4), (len(self.layout.joints), 4, 4)).copy()
        if self.fold_ids.size:
            q = np.minimum(st.q_nat, self.q_stop)
            Xf, _ = fold_family(self.gap, self.dia, self.off, self.thick, self.gaps, self.psi, q)
            X[self.fold_ids] = Xf
        if self.other_ids.size:
            X[self.other_ids] = st.X_other
        A, B, order, reached = self._tree_walk()
        step = A @ X @ np.linalg.inv(B)
        back = np.linalg.inv(step)
        poses = np.full((self.n, 4, 4), np.nan)
        poses[self.root] = root_pose
        for v, u, k, fwd in order:
            poses[v] = poses[u] @ (step[k] if fwd else back[k])
        if not reached.all():
            poses[~reached] = np.array([b.flat for b in self.layout.bodies])[~reached]
        return poses

    def _tree_walk(self) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int, bool]], np.ndarray]:
        """The joints' anchors (A, B) and the breadth-first spanning tree from the root, computed once:
        ``(body, parent, joint, joint runs parent -> body)`` in walking order, and which bodies it reaches."""
        if self._walk is None:
            J = self.layout.joints
            A = np.array([j.anchor_a for j in J]).reshape(-1, 4, 4)
            B = np.array([j.anchor_b for j in J]).reshape(-1, 4, 4)
            adj: dict[int, list[tuple[int, int, bool]]] = {}
            for k, j in enumerate(J):
                a, b = self.index[j.a], self.index[j.b]
                adj.setdefault(a, []).append((k, b, True))
                adj.setdefault(b, []).append((k, a, False))
            done = np.zeros(self.n, bool)
            done[self.root] = True
            order: list[tuple[int, int, int, bool]] = []
            queue = [self.root]
            while queue:
                nxt = []
                for u in queue:
                    for k, v, fwd in adj.get(u, []):
                        if not done[v]:
                            order.append((v, u, k, fwd))
                            done[v] = True
                            nxt.append(v)
                queue = nxt
            self._walk = (A, B, order, done)
        return self._walk


def _element_key(j: Any) -> tuple:
    """What :meth:`MechanicsModel._other_element` reads of a joint (at a given activation and profile)."""
    pr = j.primitive
    if j.kind == "stretch" and pr is not None and pr["kind"] == "linear":
        return ("linear", pr["layers"], pr["rigid_thickness_mm"], pr["diameter_mm"])
    if j.kind == "stretch" and pr is not None and pr["kind"] == "ring":
        return ("ring", pr["radius_mm"], pr["t_expanding_mm"], pr["t_rigid_mm"], pr["height_mm"])
    return (j.kind, float(j.printed_length), float(j.extension_realized) if j.kind == "stretch" else 0.0)


def ring_neck(profile: Any, wall: float) -> tuple[float, float]:
    """(length, width) mm of a ring's compliant necks (:attr:`RingStretch.neck`)."""
    from ...primitives.ring import NECK_LENGTH_VOXELS, NECK_WIDTH_VOXELS

    res = profile.printer.xy_resolution
    return NECK_LENGTH_VOXELS * res, min(NECK_WIDTH_VOXELS * res, wall)


def ring_element(radius: float, t_e: float, t_r: float, height: float, f: float, sw: Any,
                 neck: tuple[float, float] | None = None) -> tuple[float, np.ndarray]:
    """Natural length (mm) and mid-frame compliances of a ring primitive at activation ``f``.

    Two half rings of centre-line length ``S = pi R``, each a bilayer wall (expanding inside, rigid outside)
    hanging from the tabs by compliant necks (``neck`` = (length, width) mm; the primitive's own).  The
    swelling's curvature change ``dk = k_T(f)`` (Timoshenko, :mod:`evocad.physics.swelling`) is resisted at
    the ends by the necks' bending stiffness ``k_n = E H b^3 / (12 L)``: with a uniform moment along the
    half ring, the realised change is ``dk / (1 + k_n S / (2 EI))`` (``EI`` the wall's), the natural
    curvature ``1/R`` minus that, the chord ``2 sin(k S/2) / k``; the primitive spans chord + wall.
    Axial compliance: the two pinned arcs in parallel, in series with the necks (guided cantilevers,
    ``L^3 / (12 E I_n)``, two per end); the other directions: the two walls in parallel over the chord."""
    S = math.pi * radius
    e_f = float(sw.modulus(f))
    wall = LayeredStrip(height, [(0.0, t_e, e_f, sw.nu_expanding), (t_e, t_e + t_r, sw.e_rigid, sw.nu_rigid)])
    dk = float(sw.bilayer_curvature(t_e, t_r, f))
    neck_c = 0.0
    if neck is not None:
        from ...primitives.ring import neck_relief

        ln, bn = neck
        i_n = height * bn**3 / 12
        dk *= neck_relief(radius, t_e, t_r, height, neck, e_f, sw.nu_expanding, sw.e_rigid, sw.nu_rigid)
        neck_c = ln**3 / (12 * e_f * i_n)  # two ends in series, two necks in parallel at each
    k = 1.0 / radius - dk
    chord = float(arc_chord(k, S))
    axial = float(arc_axial_compliance(k, S, wall.ei_y, wall.ea)) / 2 + neck_c
    wall_z = LayeredStrip(t_e + t_r, [(0.0, height, (e_f * t_e + sw.e_rigid * t_r) / (t_e + t_r), sw.nu_rigid)])
    c = segment_compliance(chord, 2 * wall.ea, 2 * wall_z.ei_y, 2 * wall.ei_y, 2 * wall.gj, 2 * wall.ga, 2 * wall.ga)
    c[3] = axial
    return chord + t_e + t_r, c
