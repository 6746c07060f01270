"""Pictures of a trajectory (evocad.render): final PNG, activation GIF, OCP CAD Viewer animation tracks.

The trajectories here are stand-ins built by forward kinematics of the layout (what the simulator's
result looks like), so these tests do not depend on the simulator.
"""

import socket
import time

import numpy as np
import pytest

pytest.importorskip("pyvista")
iio = pytest.importorskip("imageio.v3")

from scipy.spatial.transform import Rotation  # noqa: E402

from evocad.design import load_design  # noqa: E402
from evocad.errors import ExportError  # noqa: E402
from evocad import solve_layout  # noqa: E402
from evocad.metrics import rigid_register, shape_error  # noqa: E402
from _helpers import silent_server  # noqa: E402
from evocad.render import (  # noqa: E402
    DISTANCE_TITLE,
    ViewerTracks,
    add_tracks,
    animate_in_viewer,
    assembly_placements,
    final_metrics,
    frame_registrations,
    render_final,
    render_gif,
    sample_frames,
    viewer_tracks,
)

GRID = {"name": "sine", "target": {"surface": "4*sin(2*pi*x/40)"}, "grid": {"size": [60.0, 60.0], "cells": [6, 6]},
        "alignment": {"method": "length"}}
CURVE = {"name": "c", "target": {"curve": [[0, 0], [30, 10], [60, 0]], "initial": [[0, 0], [60, 0]]},
         "alignment": {"bars": 6, "scale": "match-length"}}


def fk_trajectory(layout, n=24):
    """A stand-in simulation: forward kinematics at evenly spaced activation fractions, the root body
    held at its printed pose, registered onto the target with Kabsch."""
    from evocad.simulation.trajectory import Trajectory

    kin = layout.profile.kinetics
    fr = np.linspace(0.0, 1.0, n)
    times = np.array([0.0 if f == 0 else kin.time_at(min(f, 0.995)) for f in fr])
    root = layout.meta.get("root") or layout.bodies[0].id
    rp = layout.body(root).flat
    poses = [layout.pose(f, "realized", root_pose=rp) for f in fr]
    P = np.stack([np.stack([p[b.id] for b in layout.bodies]) for p in poses])
    pos = np.stack([layout.points(p) for p in poses])
    r, t = rigid_register(pos[-1], layout.target_points)
    reg = np.eye(4)
    reg[:3, :3] = r
    reg[:3, 3] = t
    folds = [j for j in layout.joints if j.kind == "fold"]
    ja = np.array([[180.0 - (j.fold_printed + f * (j.fold_realized - j.fold_printed)) for j in folds] for f in fr])
    return Trajectory(layout, times, fr, P, pos, ja, [j.id for j in folds], layout.target_points.copy(), reg)


@pytest.fixture(scope="module")
def grid():
    d = load_design(GRID)
    return d, fk_trajectory(solve_layout(d))


@pytest.fixture(scope="module")
def curve():
    d = load_design(CURVE)
    return d, fk_trajectory(solve_layout(d))


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _coloured(img, top=0.12, bottom=0.8, right=1.0):
    """Mask of strongly coloured pixels (the structure's colour map) in the picture area (no title, no
    colour bar): grey target, white background and dark joint disks are left out."""
    h, w = img.shape[:2]
    a = img[..., :3].astype(float)
    mx, mn = a.max(-1), a.min(-1)
    sat = (mx - mn) / np.maximum(mx, 1)
    m = (sat > 0.35) & (mx > 40)
    m[: int(top * h)] = False
    m[int(bottom * h):] = False
    m[:, int(right * w):] = False
    return m


def _extent(mask):
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return rows.max() - rows.min() + 1, cols.max() - cols.min() + 1


# ---- final PNG -------------------------------------------------------------------------------------


def test_render_final_grid(grid, tmp_path):
    d, traj = grid
    out = render_final(traj, tmp_path / "final.png", design=d, size=(640, 480))
    assert out == tmp_path / "final.png"
    img = iio.imread(out)
    assert img.shape[:2] == (480, 640)
    assert img[..., :3].std() > 20  # not blank
    assert _coloured(img).sum() > 2000  # the structure, in colour-map colours
    # the translucent target surface: light blue-grey pixels around the structure
    a = img[..., :3].astype(int)
    surf = (a[..., 2] > a[..., 0] + 5) & (a.min(-1) > 150) & (a.max(-1) < 245)
    assert surf.sum() > 2000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["final.png"]  # no temporary left


def test_render_final_curve_top_view(curve, tmp_path):
    d, traj = curve
    out = render_final(traj, tmp_path / "c.png", design=d, size=(640, 480))
    img = iio.imread(out)
    assert img.shape[:2] == (480, 640)
    h, w = _extent(_coloured(img))
    assert w > 0.8 * 640  # the 60 mm curve spans the picture (seen from above)
    assert 0.1 * w < h < 0.45 * w  # ... and shows its 10 mm apex: a flat V


def test_final_metrics_from_trajectory_or_computed(curve):
    _, traj = curve
    se = shape_error(traj.registered_positions(-1), traj.target, register=False)
    m = final_metrics(traj)
    for k in ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag"):
        assert m[k] == pytest.approx(se[k])
    traj.metrics = {"final": {"rms_mm": 1.5, "max_mm": 2.5, "rms_pct_diag": 3.5, "max_pct_diag": 4.5}}
    try:
        assert final_metrics(traj) == {"rms_mm": 1.5, "max_mm": 2.5, "rms_pct_diag": 3.5, "max_pct_diag": 4.5}
        traj.metrics = {"final.rms_mm": 0.25}
        m = final_metrics(traj)
        assert m["rms_mm"] == 0.25 and m["max_mm"] == pytest.approx(se["max_mm"])
    finally:
        traj.metrics = {}


def test_render_errors_leave_nothing(curve, tmp_path):
    d, traj = curve
    with pytest.raises(ExportError, match="does not exist"):
        render_final(traj, tmp_path / "missing" / "x.png", design=d, size=(320, 240))
    keep = tmp_path / "keep.gif"
    keep.write_bytes(b"old")
    with pytest.raises(ExportError, match="fps"):
        render_gif(traj, keep, fps=0)
    with pytest.raises(ExportError, match="size"):
        render_final(traj, tmp_path / "y.png", size=(10, 10))
    assert keep.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.gif"]


# ---- GIF -------------------------------------------------------------------------------------------


def test_render_gif_curve_flat_to_folded(curve, tmp_path):
    d, traj = curve
    t0 = time.perf_counter()
    out = render_gif(traj, tmp_path / "fold.gif", frames=8, size=(480, 360), design=d)
    dt = time.perf_counter() - t0
    frames = iio.imread(out, index=None)
    assert frames.shape[0] == 8 and frames.shape[1:3] == (360, 480)
    assert all(np.abs(frames[i].astype(int) - frames[i + 1]).mean() > 0.05 for i in range(7))
    h0, w0 = _extent(_coloured(frames[0]))
    h1, w1 = _extent(_coloured(frames[-1]))
    assert w0 > 0.8 * 480 and w1 > 0.8 * 480
    assert h0 < 0.12 * w0  # printed: a straight bar seen from above
    assert h1 > 1.5 * h0  # folded: the V
    from PIL import Image

    with Image.open(out) as im:
        durations = []
        for i in range(im.n_frames):
            im.seek(i)
            durations.append(im.info.get("duration"))
    assert abs(durations[0] - 125) <= 10 and durations[-1] >= 1000  # 8 fps (GIF: 10 ms steps), the end held
    assert dt < 15


def test_render_gif_grid(grid, tmp_path):
    d, traj = grid
    out = render_gif(traj, tmp_path / "grid.gif", frames=6, size=(400, 300))
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (6, 300, 400)
    first, last = frames[0].astype(int), frames[-1].astype(int)
    assert np.abs(first - last).mean() > 2  # flat and folded look different
    assert _coloured(frames[0]).sum() > 500 and _coloured(frames[-1]).sum() > 500
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid.gif"]


def test_render_gif_computes_no_normals_per_frame(grid, tmp_path, monkeypatch):
    """The structure's meshes carry their own normals (the tube filter's, the moved templates'), so the
    renderer computes none per frame; only the target surface, drawn once, gets them computed."""
    import pyvista as pv

    from evocad.render import drawing

    calls = []
    orig = pv.PolyData.compute_normals

    def counting(self, *a, **k):
        calls.append(self.n_points)
        return orig(self, *a, **k)

    monkeypatch.setattr(pv.PolyData, "compute_normals", counting)
    d, traj = grid
    render_gif(traj, tmp_path / "grid.gif", frames=6, size=(400, 300))
    assert len(calls) <= 2, calls  # the target surface (its mesh and its first render), not 6 frames x 5 meshes
    tpl = drawing._sphere_template(pv, 2.0, 8)
    mesh = drawing._spheres(pv, tpl, np.array([[1.0, 2.0, 3.0], [-4.0, 0.0, 1.0]]))
    radial = (np.asarray(mesh.points) - np.repeat([[1.0, 2.0, 3.0], [-4.0, 0.0, 1.0]], len(tpl[0]), axis=0)) / 2.0
    np.testing.assert_allclose(mesh.point_data.active_normals, radial, atol=1e-6)
    disk = drawing._disks(pv, drawing._disk_template(pv, 3.0, 1.0, 10), np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 5.0]]]))
    n = np.asarray(disk.point_data.active_normals)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    caps = np.abs(n[:, 2]) > 0.5  # the caps face along the span (z), the rim across it
    assert caps.any() and (~caps).any() and np.allclose(np.abs(n[caps, 2]), 1.0) and np.allclose(n[~caps, 2], 0.0)


def test_round_things_get_the_sides_their_size_on_screen_shows(grid):
    """Level of detail: a polygon within half a pixel of its circle, between the given bounds, drawn at the
    radius that keeps the close view's mean width; a small picture of a grid draws fewer sides."""
    import math

    from evocad.render import drawing
    from evocad.render.scene import _Scene

    assert drawing._sides(0.3, 4, 8) == 4 and drawing._sides(1000.0, 4, 8) == 8
    for r in (0.8, 1.3, 2.0, 3.5, 6.0, 12.0):
        n = drawing._sides(r, 3, 64)
        assert r * (1 - math.cos(math.pi / n)) <= drawing.SAGITTA_PX + 1e-12  # within half a pixel
        assert n == 3 or r * (1 - math.cos(math.pi / (n - 1))) > drawing.SAGITTA_PX  # and no more sides than that
        n, radius = drawing._lod(1.0, r, 4, 12)
        assert n * math.sin(math.pi / n) * radius == pytest.approx(12 * math.sin(math.pi / 12))
    d, traj = grid
    scene = _Scene(traj, d)
    small = drawing._Drawing(scene, (160, 120), (0.0, 1.0), anti_alias=False)
    large = drawing._Drawing(scene, (3200, 2400), (0.0, 1.0), anti_alias=False)
    try:
        assert small.sides < large.sides == 8
        assert len(small.disk[0]) < len(large.disk[0]) and len(small.sphere_node[0]) < len(large.sphere_node[0])
    finally:
        small.close()
        large.close()


def test_render_gif_final_frame_shows_its_distances(tmp_path):
    """The GIF's one colour scale is logarithmic (three decades down from the film's largest distance):
    the printed part's millimetres do not leave the final state's hundredths all one colour (a linear
    scale left most of them the bottom purple).  Viridis' green channel rises from about 0 at the bottom
    of the scale: most of the final frame's structure must be above it."""
    from evocad.simulation import simulate

    traj = simulate(solve_layout(load_design(GRID)), frames=6)
    err = [float(np.abs(traj.registered_positions(k) - traj.target).max()) for k in (0, -1)]
    assert err[1] < err[0] / 20  # a film whose last frame is far closer to the target than its first
    frames = iio.imread(render_gif(traj, tmp_path / "grid.gif", frames=4, size=(400, 300)), index=None)
    green = frames[-1][..., 1][_coloured(frames[-1])].astype(float)
    assert green.size > 500
    assert np.mean(green < 10) < 0.5, np.percentile(green, [5, 50, 95])  # linear scale: median green 1


def test_sample_frames(curve):
    _, traj = curve
    F = traj.frames
    five = sample_frames(traj, 5)  # evenly spread in activation (here: evenly by index)
    assert len(five) == 5 and five[0] == 0 and five[-1] == F - 1 and five == sorted(set(five))
    assert np.ptp(np.diff(five)) <= 1
    idx = sample_frames(traj)
    assert idx == list(range(F))  # fewer frames than the limit: all of them
    assert sample_frames(traj, [0, -1]) == [0, F - 1]
    assert sample_frames(traj, 1) == [F - 1]
    with pytest.raises(ExportError):
        sample_frames(traj, [F])


def test_frame_registrations_end_on_the_trajectory_registration(curve):
    _, traj = curve
    regs = frame_registrations(traj, [0, 5, traj.frames - 1])
    assert np.allclose(regs[traj.frames - 1], traj.registration)
    for m in regs.values():
        assert np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-9)
    # the straight printed curve (collinear points) borrows a well-defined neighbour's registration
    assert np.all(np.isfinite(regs[0]))


# ---- OCP CAD Viewer --------------------------------------------------------------------------------


def _three_js(m0, t, q):
    """Where three.js puts an object whose shown location is m0 after a "t" and a "q" track value:
    position = base position + t, quaternion = base quaternion * q."""
    m = np.eye(4)
    m[:3, :3] = (Rotation.from_matrix(m0[:3, :3]) * Rotation.from_quat(q)).as_matrix()
    m[:3, 3] = m0[:3, 3] + np.asarray(t)
    return m


def test_viewer_tracks_identity_when_flat_and_final_pose_at_the_end(grid):
    _, traj = grid
    L = traj.layout
    tr = viewer_tracks(traj, keyframes=10, duration=4.0)
    assert isinstance(tr, ViewerTracks)
    assert tr.frames[0] == 0 and tr.frames[-1] == traj.frames - 1 and len(tr.frames) == 10
    assert tr.times[0] == 0.0 and tr.times[-1] == pytest.approx(4.0) and np.all(np.diff(tr.times) > 0)
    assert len(tr.keys) == len(L.bodies)
    for b in L.bodies:
        key = f"{'bars' if b.kind == 'bar' else 'nodes'}/{b.id}"
        t, q = np.array(tr.translations[key]), np.array(tr.rotations[key])
        assert t.shape == (10, 3) and q.shape == (10, 4)
        assert np.allclose(t[0], 0, atol=1e-9) and np.allclose(q[0], [0, 0, 0, 1], atol=1e-9)
        assert np.allclose(np.linalg.norm(q, axis=1), 1)
        i = L.body_index(b.id)
        for k, f in enumerate(tr.frames):
            assert np.allclose(_three_js(b.flat, t[k], q[k]), traj.poses[f, i], atol=1e-7)
    moved = max(np.abs(np.array(tr.translations[k][-1])).max() for k in tr.keys)
    assert moved > 1.0  # the fold does move things


def test_viewer_tracks_of_the_assembly_and_add_tracks(curve, capsys):
    from evocad.assembly import build_assembly
    from ocp_tessellate.convert import to_ocpgroup

    try:
        from ocp_viewer_core.animation import Animation
        from ocp_viewer_core.show import _collect_paths
    except ImportError:  # pragma: no cover - other ocp-vscode layouts
        pytest.skip("ocp_viewer_core is not installed")

    _, traj = curve
    L = traj.layout
    asm = build_assembly(L)
    pl = assembly_placements(L, asm)
    assert {k.split("/")[0] for k in pl} == {"bars", "joints"}
    assert all(pl[f"bars/{b.id}"][0] == b.id and np.allclose(pl[f"bars/{b.id}"][1], b.flat) for b in L.bodies)
    tr = viewer_tracks(traj, pl, keyframes=6)
    for j in L.joints:
        key = f"joints/{j.id}"
        if key not in pl:
            continue
        body, m0 = pl[key]
        assert body == j.a
        i = L.body_index(j.a)
        want = traj.poses[-1, i] @ np.linalg.inv(traj.poses[0, i]) @ m0  # the joint rides on its body a
        assert np.allclose(_three_js(m0, tr.translations[key][-1], tr.rotations[key][-1]), want, atol=1e-7)

    # the paths ocp-vscode will know after showing the tree, and its own checks of every track
    group, _ = to_ocpgroup(asm.to_build123d())
    paths = _collect_paths(group, "")

    class LastShow:
        def get_last_paths(self):
            return paths

    anim = Animation(LastShow())
    capsys.readouterr()
    assert add_tracks(anim, tr) == len(pl)
    assert len(anim.tracks) == 2 * len(pl)
    assert {a for _, a, _, _ in anim.tracks} == {"t", "q"}
    assert anim.max_duration == pytest.approx(tr.times[-1])


def test_animate_in_viewer_sends_show_then_animation_to_the_port(curve, monkeypatch):
    """The whole path to the wire, with ocp-vscode's transport replaced by a recorder."""
    import ocp_vscode
    from ocp_tessellate.convert import to_ocpgroup

    import evocad.viewer

    try:
        from ocp_viewer_core.show import _collect_paths
    except ImportError:  # pragma: no cover
        pytest.skip("ocp_viewer_core is not installed")
    viewer = ocp_vscode.Animation.__self__
    comms = viewer.config.session.comms
    sent = []

    def fake_show(tree, **kw):  # what show leaves behind for Animation: the tree's paths
        group, _ = to_ocpgroup(tree)
        viewer.last_paths = _collect_paths(group, "")
        sent.append(("show", kw.get("port")))

    monkeypatch.setattr(viewer, "last_paths", list(viewer.last_paths))
    monkeypatch.setattr(ocp_vscode, "show", fake_show)
    monkeypatch.setattr(comms, "send_data", lambda data, timeit=False: sent.append(
        ("data", dict(getattr(comms, "keywords", {})).get("port"), data)))
    monkeypatch.setattr(evocad.viewer, "viewer_listening", lambda port, *a, **k: True)
    monkeypatch.setattr(evocad.viewer, "viewer_status", lambda port, *a, **k: {"states": {}})
    confirmed = []
    monkeypatch.setattr(evocad.viewer, "confirm_shown", lambda port, label, timeout: confirmed.append(label) or True)
    _, traj = curve
    port = _free_port()
    assert animate_in_viewer(traj, port=port, duration=3.0, keyframes=5) is True
    assert confirmed == [traj.layout.name]  # True only after the viewer confirmed this model's root
    assert [x[0] for x in sent] == ["show", "data"]
    assert sent[0][1] == port and sent[1][1] == port
    msg = sent[1][2]
    assert msg["type"] == "animation"
    tracks = msg["data"]
    paths = {p for p, _, _, _ in tracks}
    assert {f"/{traj.layout.name}/bars/{b.id}" for b in traj.layout.bodies} <= paths
    assert all(len(times) == 5 and times[-1] == pytest.approx(3.0) for _, _, times, _ in tracks)
    assert not getattr(comms, "keywords", {})  # the port scope was closed again
    # a viewer that never confirms: False, and a line that says why
    monkeypatch.setattr(evocad.viewer, "confirm_shown", lambda port, label, timeout: False)
    assert animate_in_viewer(traj, port=port, duration=3.0, keyframes=5) is False


def test_animate_in_viewer_without_viewer_returns_quickly(curve, capsys):
    _, traj = curve
    port = _free_port()
    t0 = time.perf_counter()
    assert animate_in_viewer(traj, port=port) is False
    assert time.perf_counter() - t0 < 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"port {port}" in err[0] and "no OCP CAD Viewer" in err[0]


def test_animate_in_viewer_on_silent_port_times_out(curve, capsys):
    _, traj = curve
    with silent_server() as port:
        t0 = time.perf_counter()
        assert animate_in_viewer(traj, port=port, timeout=2.0) is False
        assert time.perf_counter() - t0 < 10
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"port {port}" in err[0]


def test_distance_title_is_the_documented_label():
    assert DISTANCE_TITLE == "distance to target (mm)"
