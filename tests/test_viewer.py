"""evocad.show never hangs, says in one line why nothing was shown, and returns True only when a real
viewer's browser reports the model (standalone ``ocp_viewer`` + headless chromium)."""

import socket
import time

import pytest

from evocad import FoldJoint, show

from _helpers import silent_server
from evocad.viewer import viewer_listening


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_show_without_viewer_returns_quickly(capsys):
    port = _free_port()
    t0 = time.perf_counter()
    assert show(FoldJoint.for_angle(110), port=port) is False
    assert time.perf_counter() - t0 < 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"port {port}" in err[0] and "no OCP CAD Viewer" in err[0]


def test_show_on_silent_port_times_out(capsys):
    with silent_server() as port:
        assert viewer_listening(port)
        t0 = time.perf_counter()
        ok = show(FoldJoint.for_angle(110), port=port, timeout=2.0)
        dt = time.perf_counter() - t0
        assert ok is False
        assert dt < 10
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"port {port}" in err[0]


def test_to_build123d_and_cadquery_interop():
    import cadquery as cq
    from evocad import as_assembly

    j = FoldJoint.for_angle(110)
    tree = as_assembly(j).to_build123d()
    leaves = list(tree.leaves)
    assert len(leaves) == len(j.bodies())
    assert {leaf.label for leaf in leaves} == {b.name for b in j.bodies()}
    asm = as_assembly(j).to_cadquery()
    assert isinstance(asm, cq.Assembly)
    leaves = [o for o in asm.objects.values() if o.obj is not None]
    assert {o.material.name for o in leaves} == {"rigid", "expanding"}
    vol = sum(o.obj.Volume() for o in asm.objects.values() if o.obj is not None)
    assert abs(vol - sum(b.shape.volume for b in j.bodies())) < 1e-6


# --------------------------------------------------------------------------------------------------
# Against the real standalone viewer
# --------------------------------------------------------------------------------------------------

from _browser import browser, needs_browser, standalone_viewer  # noqa: E402


@pytest.mark.browser
def test_show_is_confirmed_by_a_real_viewer_with_a_browser(capsys):
    needs_browser()
    with standalone_viewer() as port, browser() as b:
        page = b.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"http://127.0.0.1:{port}/viewer")
        page.wait_for_function("() => document.querySelector('canvas') !== null", timeout=20000)
        time.sleep(1.0)  # the page registers itself with the viewer over its websocket
        assert show(FoldJoint.for_angle(110), port=port, timeout=20.0, name="joint", fit_camera=True) is True
        # the same name again: the new model gets a fresh root label and is confirmed on its own
        assert show(FoldJoint.for_angle(120), port=port, timeout=20.0, name="joint") is True
        assert capsys.readouterr().err == ""
        assert errors == []


def test_show_without_a_browser_says_so(capsys):
    with standalone_viewer() as port:
        t0 = time.perf_counter()
        assert show(FoldJoint.for_angle(110), port=port, timeout=3.0) is False
        assert time.perf_counter() - t0 < 15
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no browser" in err[0] and f"port {port}" in err[0]


def test_public_names():
    import evocad.viewer as v

    assert v._run_bounded is v.run_bounded
    assert v.run_bounded(lambda: 1 / 0, 1.0)[1].__class__ is ZeroDivisionError
