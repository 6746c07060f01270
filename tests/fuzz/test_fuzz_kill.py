"""Kill a small build at random moments: the output folder is always the old complete set or the new
complete set, and the next run cleans the staging a killed run left (issue 12, item 3)."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from _fuzz import cli_env, run_cli, snapshot

pytestmark = pytest.mark.slow  # subprocess builds killed at random points: in make test, not test-fast

DESIGN = """name = "kill"
[target]
surface = "{amp}*sin(2*pi*x/40)"
[grid]
size = [20.0, 20.0]
cells = [2, 2]
"""


def _complete(folder: Path, amp: str) -> bool:
    """The folder holds one whole build of the design with amplitude ``amp``: every file parses."""
    names = {p.name for p in folder.iterdir()}
    want = {"kill.step", "kill.3mf", "kill.layout.json", "kill.report.json", "kill_rigid.stl", "kill_expanding.stl"}
    if not want <= names:
        return False
    lay = json.loads((folder / "kill.layout.json").read_text())
    if f"{amp}*sin" not in json.dumps(lay.get("design", {})):
        return False
    json.loads((folder / "kill.report.json").read_text())
    for stl in ("kill_rigid.stl", "kill_expanding.stl"):
        b = (folder / stl).read_bytes()
        if len(b) != 84 + 50 * int.from_bytes(b[80:84], "little"):
            return False
    with zipfile.ZipFile(folder / "kill.3mf") as z:
        if z.testzip() is not None:
            return False
    return (folder / "kill.step").read_text(errors="replace").rstrip().endswith("END-ISO-10303-21;")


def _staging(work: Path) -> list[Path]:
    return [p for p in work.iterdir() if p.name.startswith(".out.staging.")]


def test_killed_builds_leave_the_old_or_the_new_set(tmp_path):
    work = tmp_path
    out = work / "out"
    (work / "d.toml").write_text(DESIGN.format(amp="2"))
    t0 = time.perf_counter()
    first = run_cli(["build", "d.toml", "-o", "out", "--quiet"], cwd=work)
    full = time.perf_counter() - t0
    assert first.returncode == 0, first.stderr
    assert _complete(out, "2")
    rng = random.Random(12)
    state = snapshot(out)
    current = "2"
    outcomes = []
    for k in range(4):
        amp = "3" if current == "2" else "2"
        (work / "d.toml").write_text(DESIGN.format(amp=amp))
        proc = subprocess.Popen([sys.executable, "-m", "evocad", "build", "d.toml", "-o", "out", "--quiet"], cwd=work,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=cli_env())
        time.sleep(rng.uniform(0.3, 1.1) * full)
        sig = signal.SIGKILL if k % 2 == 0 else signal.SIGINT
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        now = snapshot(out)
        if now == state:
            outcomes.append("old")
        else:
            assert _complete(out, amp), f"kill {k} ({sig.name}) left a mixed folder: {sorted(now)}; {err.decode()}"
            state, current = now, amp
            outcomes.append("new")
        if sig == signal.SIGINT and proc.returncode not in (0, -signal.SIGINT):
            # caught by evocad: one line (-SIGINT: the signal came before Python's handler existed or
            # after it was removed at exit, and the default action ended the process silently)
            assert proc.returncode == 130 and len(err.decode().strip().splitlines()) == 1, (proc.returncode, err.decode())
    # a clean run afterwards cleans whatever staging the killed runs left (plus one planted here, as a
    # SIGKILL during a 134 MB write would leave it)
    stale = work / ".out.staging.killed1"
    stale.mkdir(exist_ok=True)
    (stale / "kill.step").write_bytes(b"x" * 4096)
    amp = "3" if current == "2" else "2"
    (work / "d.toml").write_text(DESIGN.format(amp=amp))
    last = run_cli(["build", "d.toml", "-o", "out", "--quiet"], cwd=work)
    assert last.returncode == 0, last.stderr
    assert _complete(out, amp) and _staging(work) == [], (outcomes, _staging(work))


def test_second_concurrent_build_into_one_folder_is_refused(tmp_path):
    # the first job is a 4 x 4 grid (seconds of B-rep work after it took the lock); the second is refused
    # at its lock, before any heavy import
    (tmp_path / "d.toml").write_text(DESIGN.format(amp="2").replace("cells = [2, 2]", "cells = [4, 4]"))
    (tmp_path / "e.toml").write_text(DESIGN.format(amp="3").replace('"kill"', '"other"'))
    first = subprocess.Popen([sys.executable, "-m", "evocad", "build", "d.toml", "-o", "out", "--quiet"], cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=cli_env())
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not any(p.name.startswith(".out.staging.") for p in tmp_path.iterdir()):
            time.sleep(0.05)
        second = run_cli(["build", "e.toml", "-o", "out", "--quiet"], cwd=tmp_path)
    finally:
        _, err = first.communicate(timeout=180)
    assert first.returncode == 0, err.decode()
    assert second.returncode == 2
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "another evocad job" in lines[0] and "out" in lines[0], second.stderr
    assert not (tmp_path / "out" / "other.step").exists() and (tmp_path / "out" / "kill.step").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_startup_is_one_line(tmp_path, sig):
    (tmp_path / "d.toml").write_text(DESIGN.format(amp="2"))
    # a shell that starts jobs in the background starts them with SIGINT ignored: give the child the default
    proc = subprocess.Popen([sys.executable, "-m", "evocad", "build", "d.toml", "-o", "out"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=cli_env(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(0.6)  # inside the imports of the command, or its first stage (the kernel loads after the layout)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    text = err.decode().strip()
    assert proc.returncode in (130, 143, -sig), text
    # one line for the signal, after the progress line of the stage it stopped, if one had begun
    said = [ln for ln in text.splitlines() if not ln.startswith("evocad build kill: [")]
    assert "Traceback" not in text and len(said) == 1 and "nothing written" in said[0], text
    assert not (tmp_path / "out").exists() or _complete(tmp_path / "out", "2")
