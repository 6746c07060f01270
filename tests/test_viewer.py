"""evocad.show never hangs and says in one line why nothing was shown."""

import socket
import time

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
    names = [n for n in asm.objects if n != asm.name]
    assert any(n.endswith("@expanding") for n in names) and any(n.endswith("@rigid") for n in names)
    vol = sum(o.obj.Volume() for o in asm.objects.values() if o.obj is not None)
    assert abs(vol - sum(b.shape.volume for b in j.bodies())) < 1e-6
