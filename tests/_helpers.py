"""Shared test helpers: PrusaSlicer runner and the small assemblies the export tests write."""

import contextlib
import os
import socket
import threading
import shutil
import subprocess
from pathlib import Path

import pytest
from build123d import Location

from evocad import Assembly, FoldJoint, LinearStretch

PRUSA = shutil.which("prusa-slicer")
needs_prusa = pytest.mark.skipif(PRUSA is None, reason="prusa-slicer is not on PATH (CI installs it)")


def run_prusa(args: list[str], home: Path, timeout: float = 180.0) -> subprocess.CompletedProcess:
    """Run PrusaSlicer headless with a private HOME so it never touches the user's configuration."""
    home.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"), XDG_DATA_HOME=str(home / ".local"))
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return subprocess.run([PRUSA, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=home)


def hand_assembly() -> Assembly:
    """One fold-joint prototype placed 3 times, plus a sub-assembly (fold + linear stretch) placed twice."""
    j = FoldJoint.for_angle(109)
    proto = j.prototype()
    sub = Assembly("sub")
    sub.add(proto, Location((0.0, 20.0, 0.0)) * j.placement, "sub_fold")
    sub.add(LinearStretch.for_extension(2.6).part(), Location((0.0, 30.0, 1.0)), "sub_linear")
    top = Assembly("top")
    for i in range(3):
        top.add(proto, Location((15.0 * i, 0.0, 2.0 * i), (0.0, 0.0, 1.0), 30.0 * i) * j.placement, f"fold_{i}")
    top.add(sub, Location((0.0, 0.0, 5.0)), "sub_a")
    top.add(sub, Location((60.0, 0.0, 5.0), (1.0, 0.0, 0.0), 90.0), "sub_b")
    return top


@contextlib.contextmanager
def silent_server():
    """A local TCP port that accepts connections and never answers (a hung 'viewer'); yields the port."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns, stop = [], threading.Event()

    def accept() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
                conns.append(c)
            except OSError:
                pass

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        th.join(2)
        for c in conns:
            c.close()
        srv.close()
