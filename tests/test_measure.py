"""evocad measure: markers and scans of an activated print against the prediction and the target.

The prediction files come from a real simulation (write_final_stl / write_markers_csv); the 'prints' are
made from them: rigidly moved, in another unit, with a known local dent and noise.  measure must report
the dent's RMS and max within 10 %; bad scans give clear errors and write nothing.
"""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from evocad.design import load_design
from evocad.errors import DesignError, EvocadError
from evocad.app.lab.measure import ScanError, measure
from evocad.app.lab.parts import marker_ids, skeleton_mesh, write_final_stl, write_markers_csv
from evocad.app.lab.registration import SurfaceSamples

MOVE = Rotation.from_euler("zyx", [37.0, -21.0, 64.0], degrees=True).as_matrix()
SHIFT = np.array([120.0, -45.0, 33.0])


def moved(p):
    return np.asarray(p) @ MOVE.T + SHIFT


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """An asymmetric grid, simulated; its layout, final STL and markers in one folder."""
    from evocad import solve_layout
    from evocad.simulation import simulate

    d = load_design({"name": "bump", "target": {"surface": "x*x/120 + y*y*y/4000"},
                     "grid": {"size": [48.0, 36.0], "cells": [4, 3]}})
    lay = solve_layout(d)
    traj = simulate(lay, frames=4)
    folder = tmp_path_factory.mktemp("sim")
    (folder / "bump.layout.json").write_text(lay.to_json())
    write_final_stl(traj, folder / "bump.final.stl")
    write_markers_csv(traj, folder / "bump.markers.csv")
    return folder, traj


def test_final_stl_and_markers_are_the_final_state(sim):
    folder, traj = sim
    mesh = trimesh.load(folder / "bump.final.stl")
    assert mesh.is_watertight and mesh.volume > 0
    pts = traj.positions[-1]
    # every node centre lies inside the part, in world millimetres
    import igl

    wn = igl.winding_number(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), np.asarray(pts, float))
    assert np.allclose(wn, 1.0, atol=1e-6)
    rows = (folder / "bump.markers.csv").read_text().splitlines()
    assert rows[0] == "id,x,y,z" and len(rows) == 1 + len(pts)
    ids = [r.split(",")[0] for r in rows[1:]]
    assert ids == marker_ids(traj.layout) == list(traj.layout.point_bodies)
    xyz = np.array([[float(v) for v in r.split(",")[1:]] for r in rows[1:]])
    assert np.allclose(xyz, pts, atol=1e-5)
    # the part is the union of the bodies: its extent is the markers' plus a bar radius or a hub
    assert np.all(mesh.bounds[0] < pts.min(0)) and np.all(mesh.bounds[1] > pts.max(0))


def _write_markers(path, ids, pts, scale=1.0):
    path.write_text("id,x,y,z\n" + "".join(f"{i},{p[0] / scale:.6f},{p[1] / scale:.6f},{p[2] / scale:.6f}\n"
                                            for i, p in zip(ids, pts)))


def test_markers_report_the_dent(sim, tmp_path):
    folder, traj = sim
    ids = marker_ids(traj.layout)
    pts = traj.positions[-1].copy()
    rng = np.random.default_rng(4)
    dent = np.zeros_like(pts)
    dent[5] = [0.0, 0.0, -1.2]
    dent[6] = [0.0, 0.0, -0.7]
    noise = rng.normal(0, 0.02, pts.shape)
    printed = moved(pts + dent + noise)
    keep = [k for k in range(len(ids)) if k not in (0, 13)]  # two markers lost
    scan = tmp_path / "print1.csv"
    _write_markers(scan, [ids[k] for k in keep], printed[keep] / 10.0, 1.0)  # written in cm
    s = measure(folder / "bump.layout.json", scan, tmp_path / "out", units="cm")
    truth = np.linalg.norm(dent + noise, axis=1)[keep]
    true_rms, true_max = float(np.sqrt(np.mean(truth**2))), float(truth.max())
    vp = s["vs_prediction"]
    print(f"markers: measured RMS {vp['rms_mm']:.4f} mm (true {true_rms:.4f}), max {vp['max_mm']:.4f} (true {true_max:.4f})")
    assert vp["rms_mm"] == pytest.approx(true_rms, rel=0.10)
    assert vp["max_mm"] == pytest.approx(true_max, rel=0.10)
    assert s["registration"]["matched"] == len(keep) and set(s["registration"]["missing"]) == {ids[0], ids[13]}
    assert s["prediction"].startswith("simulation")
    # against the target the simulated print is off by the simulation's own error plus the dent
    assert s["vs_target"]["rms_mm"] > 0 and s["vs_target"]["points"] == len(keep)
    written = json.loads((tmp_path / "out" / "print1.measure.json").read_text())
    assert written["vs_prediction"]["rms_mm"] == pytest.approx(vp["rms_mm"])
    assert (tmp_path / "out" / "print1.measure.png").stat().st_size > 10_000


def _dent_field(points, normals, centre, radius, height):
    """A smooth local bump of ``height`` mm along the surface normals (outward: on a convex tube the
    distance back to the undented surface is then exactly the displacement)."""
    r = np.linalg.norm(points - centre, axis=1)
    w = np.clip(1 - (r / radius) ** 2, 0, None) ** 2
    return height * w[:, None] * normals


def _bar_top(traj, k):
    """A point on top of the k-th longest bar's middle (final state, mm): away from nodes and joints."""
    lay = traj.layout
    bars = sorted((i for i, b in enumerate(lay.bodies) if b.kind == "bar"), key=lambda i: -lay.bodies[i].length)
    i = bars[k]
    m = traj.poses[-1][i]
    return m[:3, :3] @ np.array([lay.bodies[i].length / 2, 0.0, lay.profile.bar.diameter / 2]) + m[:3, 3]


def test_point_cloud_scan_reports_the_dent(sim, tmp_path):
    folder, traj = sim
    mesh = trimesh.load(folder / "bump.final.stl")
    pts, face = trimesh.sample.sample_surface_even(mesh, 25000, seed=11)
    normals = mesh.face_normals[face]
    centre = _bar_top(traj, 0)
    disp = _dent_field(pts, normals, centre, 2.5, 0.8)
    rng = np.random.default_rng(5)
    noise = rng.normal(0, 0.015, pts.shape)
    scanned = pts + disp + noise
    truth = np.abs(np.einsum("ij,ij->i", disp + noise, normals))  # distance to the surface, to 2nd order
    scan = tmp_path / "scan.xyz"
    np.savetxt(scan, moved(scanned) / 25.4, fmt="%.7f", header="x y z (inch)")
    s = measure(folder / "bump.layout.json", scan, tmp_path / "out", units="inch")
    vp = s["vs_prediction"]
    t_rms, t_max = float(np.sqrt(np.mean(truth**2))), float(truth.max())
    print(f"point cloud: measured RMS {vp['rms_mm']:.4f} mm (true {t_rms:.4f}), max {vp['max_mm']:.4f} (true {t_max:.4f}); "
          f"registration residual {s['registration']['residual_rms_mm']:.4f} mm")
    assert vp["rms_mm"] == pytest.approx(t_rms, rel=0.10)
    assert vp["max_mm"] == pytest.approx(t_max, rel=0.10)
    # the recovered pose is the inverse of the applied move
    m = np.array(s["registration"]["transform"])
    assert np.allclose(m[:3, :3] @ MOVE, np.eye(3), atol=2e-3)


def test_mesh_scan_in_cm_reports_the_dent(sim, tmp_path):
    folder, traj = sim
    mesh = trimesh.load(folder / "bump.final.stl")
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.6)
    dented = trimesh.Trimesh(v, f)
    n = dented.vertex_normals
    centre = _bar_top(traj, 3)
    rng = np.random.default_rng(6)
    dented.vertices = v + _dent_field(v, n, centre, 2.5, 0.8) + rng.normal(0, 0.01, v.shape)
    scan = trimesh.Trimesh(moved(dented.vertices) / 10.0, dented.faces)
    path = tmp_path / "scan_cm.ply"
    scan.export(path)
    s = measure(folder / "bump.layout.json", path, tmp_path / "out", units="cm")
    # the truth: the same scan points, put back by the known pose, against the prediction
    ref = SurfaceSamples(mesh.vertices, mesh.faces, count=1000)
    from evocad.app.lab.measure import read_scan_points

    pts = read_scan_points(path, 10.0)
    d = ref.distance((pts - SHIFT) @ MOVE)
    vp = s["vs_prediction"]
    print(f"mesh scan: measured RMS {vp['rms_mm']:.4f} mm (true {np.sqrt(np.mean(d**2)):.4f}), max {vp['max_mm']:.4f} "
          f"(true {d.max():.4f})")
    assert vp["rms_mm"] == pytest.approx(float(np.sqrt(np.mean(d**2))), rel=0.10)
    assert vp["max_mm"] == pytest.approx(float(d.max()), rel=0.10)
    assert 0.7 < vp["max_mm"] < 0.9


def test_prediction_from_the_layout_without_simulation_files(sim, tmp_path):
    folder, traj = sim
    lay = tmp_path / "bump.layout.json"
    lay.write_bytes((folder / "bump.layout.json").read_bytes())
    pose = traj.layout.pose(1.0, "realized")
    pts = traj.layout.points(pose)
    scan = tmp_path / "m.csv"
    _write_markers(scan, marker_ids(traj.layout), moved(pts))
    s = measure(lay, scan, tmp_path / "out")
    assert s["prediction"].startswith("layout")
    assert s["vs_prediction"]["max_mm"] < 1e-6
    # the scan is the layout's realized kinematic pose: its error to the target is that pose's error
    from evocad.metrics import shape_error

    want = shape_error(pts, traj.layout.target_points, register=True)["rms_mm"]
    assert s["vs_target"]["rms_mm"] == pytest.approx(want, rel=1e-3, abs=1e-6)


BAD_SCANS = {
    "empty.stl": (b"", "cannot read the scan|no geometry|no points"),
    "nan.xyz": (b"0 0 0\n1 0 0\nnan 1 0\n" + b"".join(b"%d %d 1\n" % (i, i % 3) for i in range(20)), "non-finite"),
    "scan.txt": (b"0 0 0\n", "unknown scan extension '.txt'"),
    "few.csv": (b"id,x,y,z\nn0_0,0,0,0\nn1_0,10,0,0\nzz,1,2,3\n", r"only 2 marker\(s\) match.*needs >= 3"),
    "unknown.csv": (b"id,x,y,z\na,0,0,0\nb,10,0,0\nc,0,10,0\n", "no marker id matches the layout"),
    "columns.csv": (b"name,x,y\nn0_0,0,0\n", r"missing column\(s\) id, z"),
    "dup.csv": (b"id,x,y,z\nn0_0,0,0,0\nn0_0,1,0,0\n", "appears twice"),
    "text.csv": (b"id,x,y,z\nn0_0,0,zero,0\n", "row 2: expected an id and three numbers"),
    "blank.csv": (b"\n\n", "empty markers file"),
}


@pytest.mark.parametrize("name", sorted(BAD_SCANS))
def test_bad_scans_error_cleanly_and_write_nothing(sim, tmp_path, name):
    folder, _ = sim
    data, pattern = BAD_SCANS[name]
    scan = tmp_path / name
    scan.write_bytes(data)
    with pytest.raises(ScanError, match=pattern) as ei:
        measure(folder / "bump.layout.json", scan, tmp_path / "out")
    assert name in str(ei.value)
    assert not (tmp_path / "out").exists()


def test_bad_units_and_layout(sim, tmp_path):
    folder, _ = sim
    with pytest.raises(ScanError, match="unknown units 'km'"):
        measure(folder / "bump.layout.json", folder / "bump.markers.csv", tmp_path / "o", units="km")
    bad = tmp_path / "x.layout.json"
    bad.write_text("{}")
    with pytest.raises(DesignError, match="x.layout.json"):
        measure(bad, folder / "bump.markers.csv", tmp_path / "o")
    with pytest.raises(EvocadError, match="not found"):
        measure(folder / "bump.layout.json", tmp_path / "none.stl", tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_skeleton_mesh_of_the_target_pose_is_watertight(sim):
    _, traj = sim
    lay = traj.layout
    v, t = skeleton_mesh(lay, np.array([b.target for b in lay.bodies]))
    m = trimesh.Trimesh(v, t)
    assert m.is_watertight and m.is_winding_consistent
