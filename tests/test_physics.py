"""The physics core: one joint transform for primitives, layout and simulator; one tree walk; the
calibrated ideal joints through the profile's public API."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from evocad import ParameterError, load_profile
from evocad import physics
from evocad.chain import Chain, joint_fold_at
from evocad.layout.model import Joint, Layout, LayoutBody
from evocad.primitives import Bar, FoldJoint, FoldParams, LinearParams, LinearStretch, RingParams, RingStretch
from evocad.simulation import CompiledLayout

FRACTIONS = (0.0, 0.37, 1.0)


@pytest.fixture(scope="module")
def profile():
    return load_profile()


def _random_fold(rng, p):
    """A valid FoldJoint with random gap and stopper diameter (inside and beyond Table 1), printed fold
    in (-back limit, stop), plane rotation and direction."""
    lo, hi = p.fold_distance_range()
    f = p.fold
    while True:
        gap = float(rng.uniform(0.5 * lo, 1.5 * hi))
        dia = float(rng.uniform(f.min_stopper_diameter, f.max_stopper_diameter))
        try:
            j = FoldJoint(gap, dia, plane_rotation=float(rng.uniform(-180, 180)), direction=int(rng.choice([-1, 1])),
                          bar_length=0.0, profile=p)
            pf = float(rng.uniform(-0.999 * j.back_limit_fold, 0.999 * j.stop_fold))
            return FoldJoint(gap, dia, plane_rotation=j.plane_rotation, direction=j.direction, printed_fold=pf,
                             bar_length=0.0, profile=p)
        except ParameterError:
            continue


def _random_stretch(rng, p):
    if rng.random() < 0.5:
        return LinearStretch.for_extension(float(rng.uniform(p.linear.step / 2, 6.0)), p)
    return RingStretch.for_extension(float(rng.uniform(3.8, 9.0)), p)


def _layout_joint(k: int, prim, a: str, b: str, anchor_a=None) -> Joint:
    """The layout joint a primitive describes (as the quantizer writes it)."""
    eye = np.eye(4)
    aa = eye if anchor_a is None else anchor_a
    if isinstance(prim, FoldJoint):
        return Joint(f"j{k}", "fold", a, b, aa, eye, fold_required=prim.stop_fold, fold_realized=prim.stop_fold,
                     fold_printed=prim.printed_fold, plane_rotation=prim.plane_rotation, direction=prim.direction,
                     primitive=prim.to_params().to_dict(), printed_length=prim.length)
    return Joint(f"s{k}", "stretch", a, b, aa, eye, primitive=prim.to_params().to_dict(),
                 extension_required=prim.extension, extension_realized=prim.extension,
                 printed_length=prim.printed_length, ideal_length=prim.printed_length)


def _primitive_transform(prim, fraction: float) -> np.ndarray:
    if isinstance(prim, FoldJoint):
        return prim.transform(joint_fold_at(prim, fraction))
    return prim.transform(fraction)


def _bodies(n: int) -> list[LayoutBody]:
    return [LayoutBody(f"b{i}", "bar", np.eye(4), np.eye(4), length=1.0) for i in range(n)]


def test_thousand_random_joints_one_transform(profile):
    rng = np.random.default_rng(2026)
    prims = [_random_fold(rng, profile) if rng.random() < 0.7 else _random_stretch(rng, profile) for _ in range(1000)]
    joints = [_layout_joint(k, e, f"b{k}", f"b{k + 1}") for k, e in enumerate(prims)]
    lay = Layout("random", "curve", "given", profile, _bodies(len(prims) + 1), joints, meta={"root": "b0"})
    compiled = CompiledLayout(lay)
    kinds = {type(e).__name__ for e in prims}
    assert kinds == {"FoldJoint", "LinearStretch", "RingStretch"}
    folds = np.array([joint_fold_at(e, 0.0) for e in prims if isinstance(e, FoldJoint)])
    assert folds.min() < 0 < folds.max()  # both fold senses are exercised
    for f in FRACTIONS:
        x_prim = np.array([_primitive_transform(e, f) for e in prims])
        x_joint = np.array([j.transform(f, profile) for j in joints])
        x_sim = compiled.transforms(f)
        assert np.abs(x_prim - x_joint).max() < 1e-12
        assert np.abs(x_prim - x_sim).max() < 1e-12
        # and the transforms are proper rigid motions
        r = x_sim[:, :3, :3]
        assert np.abs(r @ r.transpose(0, 2, 1) - np.eye(3)).max() < 1e-12


def test_fold_transform_is_a_hinge_in_its_plane(profile):
    """X turns +X toward n(psi) = (0, sin psi, cos psi) by the fold, about an axis normal to both."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        j = _random_fold(rng, profile)
        u = float(rng.uniform(0.0, j.stop_fold))
        x = j.transform(u)
        psi = math.radians(j.effective_plane_rotation)
        n = np.array([0.0, math.sin(psi), math.cos(psi)])
        e1 = x[:3, 0]
        assert e1 @ n == pytest.approx(math.sin(math.radians(u)), abs=1e-12)
        assert e1[0] == pytest.approx(math.cos(math.radians(u)), abs=1e-12)
        assert np.allclose(x[:3, :3], physics.hinge_rotation(u, j.effective_plane_rotation), atol=1e-12)


def test_direction_minus_one_is_the_plane_turned_half_way(profile):
    a = FoldJoint(0.3, plane_rotation=30.0, direction=-1, profile=profile, bar_length=0.0)
    b = FoldJoint(0.3, plane_rotation=210.0, direction=1, profile=profile, bar_length=0.0)
    assert np.abs(a.transform(a.stop_fold) - b.transform(b.stop_fold)).max() < 1e-12


def _chain_and_layout(profile):
    p = profile
    elements = [Bar(10.0, profile=p), FoldJoint.for_angle(110.0, 20.0, profile=p, bar_length=0.0), Bar(8.0, profile=p),
                LinearStretch.for_extension(1.3, p), Bar(6.0, profile=p),
                FoldJoint.for_angle(100.0, -75.0, direction=-1, profile=p, bar_length=0.0, printed_fold=-5.0),
                Bar(7.0, profile=p), RingStretch.for_extension(4.0, p), Bar(5.0, profile=p),
                FoldJoint.for_angle(118.0, 140.0, profile=p, bar_length=0.0, printed_fold=12.0), Bar(9.0, profile=p)]
    chain = Chain(elements)
    flat = chain.frames(0.0)
    bars = [i for i, e in enumerate(elements) if isinstance(e, Bar)]
    bodies = [LayoutBody(f"b{i}", "bar", flat[i], flat[i], length=elements[i].length) for i in bars]
    joints = [_layout_joint(i, elements[i], f"b{i - 1}", f"b{i + 1}", anchor_a=physics.tx4(elements[i - 1].length))
              for i in range(len(elements)) if not isinstance(elements[i], Bar)]
    lay = Layout("chain", "curve", "given", p, bodies, joints, meta={"root": "b0"})
    return chain, lay, bars


@pytest.mark.parametrize("fraction", [0.0, 0.25, 0.8, 1.0])
def test_chain_forward_kinematics_equals_layout_pose_and_simulator(profile, fraction):
    chain, lay, bars = _chain_and_layout(profile)
    frames = chain.frames(fraction)
    poses = lay.pose(fraction, root="b0", root_pose=frames[0])
    fk = CompiledLayout(lay).fk(fraction)
    for k, i in enumerate(bars):
        assert np.abs(poses[f"b{i}"] - frames[i]).max() < 1e-12
        assert np.abs(fk[k] - frames[i]).max() < 1e-12


def test_tree_walk_satisfies_every_joint_of_a_random_tree():
    """W_b B = W_a A X for every joint the plan uses, on a random tree with joints given both ways round,
    a preferred order, loops (extra joints the plan must skip) and an unreachable body."""
    rng = np.random.default_rng(11)
    n = 300
    parent = [int(rng.integers(0, k)) for k in range(1, n)]
    a, b = [], []
    for child, par in zip(range(1, n), parent):
        if rng.random() < 0.5:
            a.append(par), b.append(child)
        else:
            a.append(child), b.append(par)
    for _ in range(20):  # loop-closing joints
        i, j = rng.integers(0, n, 2)
        a.append(int(i)), b.append(int(j))
    n_all = n + 1  # body n is unreachable
    nj = len(a)

    def rand_pose(m):
        return physics.homogeneous(physics.rodrigues(rng.normal(0, 1.0, (m, 3))), rng.normal(0, 10.0, (m, 3)))

    A, B, X = rand_pose(nj), rand_pose(nj), rand_pose(nj)
    order = list(rng.permutation(nj))
    plan = physics.tree_plan(a, b, 0, n_all, order)
    assert len(plan.joint) == n - 1 and sorted(plan.placed) == list(range(n))
    root = rand_pose(1)[0]
    W = physics.walk(plan, physics.joint_steps(A, B, X), root)
    assert np.array_equal(W[0], root) and np.array_equal(W[n], np.eye(4))
    for k in plan.joint:
        lhs = W[b[k]] @ B[k]
        rhs = W[a[k]] @ A[k] @ X[k]
        assert np.abs(lhs - rhs).max() < 1e-9 * (1 + np.abs(rhs).max())
    # the levels are a valid order: every source is placed before its destination
    depth = dict(zip(plan.dst.tolist(), plan.level.tolist()))
    depth[0] = 0
    assert all(depth[s] == lv - 1 for s, lv in zip(plan.src.tolist(), plan.level.tolist()))


def test_ideal_gap_inverts_the_calibration(profile):
    for column in ("real", "expected"):
        amin, amax = profile.fold_range(column)
        inside = np.linspace(180.0 - amax, 180.0 - amin, 41)
        g = physics.ideal_gap(profile, inside, column)
        assert np.allclose(profile.fold_angle(g, column), 180.0 - inside, atol=1e-10, rtol=0)
        beyond = np.concatenate([np.linspace(1.0, 180.0 - amax - 1.0, 10), np.linspace(180 - amin + 1.0, 150.0, 10)])
        g = physics.ideal_gap(profile, beyond, column)
        assert np.allclose(profile.fold_angle(g, column, extrapolate=True), 180.0 - beyond, atol=1e-10, rtol=0)
        assert np.array_equal(physics.ideal_gap(profile, np.array([0.0, -3.0]), column), [0.0, 0.0])
        off = physics.ideal_offset(profile, g, column)
        assert np.array_equal(off, [profile.fold_offset(float(x), column) for x in g])


def test_ideal_fold_distance_scalar_and_array_agree(profile):
    folds = np.array([0.0, 1e-15, 5.0, 60.0, 75.0, 150.0, 185.0])
    arr = profile.ideal_fold_distance(folds)
    assert arr.shape == folds.shape and arr[0] == 0.0
    assert np.allclose(arr, [profile.ideal_fold_distance(float(f)) for f in folds], atol=1e-15, rtol=0)
    assert arr[1] < 1e-15 and np.all(np.diff(arr[1:]) > 0)


def test_typed_params_round_trip_the_layout_dicts(profile):
    j = FoldJoint.for_angle(112.0, 33.0, direction=-1, profile=profile, printed_fold=4.0)
    lin = LinearStretch.for_extension(2.0, profile)
    ring = RingStretch.for_extension(4.0, profile)
    for prim, cls in ((j, FoldParams), (lin, LinearParams), (ring, RingParams)):
        params = prim.to_params()
        d = params.to_dict()
        assert d["kind"] == prim.kind and cls.from_dict(d) == params
    assert set(j.to_params().to_dict()) == {"kind", "gap_mm", "stopper_diameter_mm", "offset_mm", "gaps",
                                            "stop_fold_deg", "stop_angle_deg", "calibrated", "column", "length_mm",
                                            "printed_fold_deg", "lever_mm", "lever_offset_mm", "contact_radius_mm"}
    back = FoldJoint.from_params(j.to_params(), plane_rotation=33.0, direction=-1, profile=profile)
    assert back._key()[:-3] == FoldJoint(j.gap, j.stopper_diameter, printed_fold=4.0, profile=profile,
                                         bar_length=0.0)._key()[:-3]
    assert LinearStretch.from_params(lin.to_params(), profile).describe() == lin.describe()
    assert RingStretch.from_params(ring.to_params(), profile).describe() == ring.describe()
    from evocad import DesignError

    with pytest.raises(DesignError, match="expected ring"):
        RingParams.from_dict(lin.to_params().to_dict())
    with pytest.raises(DesignError, match="lack 'layers'"):
        LinearParams.from_dict({"kind": "linear"})


PHYSICS = Path(__file__).resolve().parents[1] / "src" / "evocad" / "physics"
ALLOWED = {"numpy", "scipy", "evocad.profile", "evocad.errors", "__future__", "dataclasses", "typing", "math"}


def test_physics_imports_only_the_profile_and_numerics():
    """Module- and function-level imports of evocad.physics (the app helper's contract test covers the
    whole package graph; this one pins the core)."""
    for path in PHYSICS.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = "evocad" if node.level == 2 else "evocad.physics"
                    names = [f"{base}.{node.module}" if node.module else base]
                else:
                    names = [node.module or ""]
            else:
                continue
            for name in names:
                ok = name.startswith("evocad.physics") or any(name == m or name.startswith(m + ".") for m in ALLOWED)
                assert ok, f"{path.name} imports {name}"
