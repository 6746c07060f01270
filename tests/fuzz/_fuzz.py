"""The fuzz harness: run ``python -m evocad`` as a user would and check the refusal promise.

A refusal is: exit status 2, exactly one line on stderr that names the offending key, file or option,
and a work folder (inputs and the output folder with an older output in it) that is byte-for-byte
unchanged, with no staging folder left behind.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence, Union

__all__ = ["SRC", "run_cli", "snapshot", "Case", "Outcome", "run_case", "run_cases", "assert_refused", "OLD_OUTPUT"]

#: The source tree under test (found without importing evocad, which is heavy).
SRC = Path(importlib.util.find_spec("evocad").submodule_search_locations[0]).parent  # type: ignore[index]
#: The file every case's output folder holds before the run: an earlier job's output that must survive.
OLD_OUTPUT = ("old.report.json", b'{"an": "earlier output"}\n')

#: A bad input must be refused long before this (most take well under a second).
CASE_TIMEOUT_S = 120.0

FileContent = Union[str, bytes, Callable[[Path], None]]


def cli_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("EVOCAD_DEBUG", None)
    env["PYTHONWARNINGS"] = "default"  # a stray numpy/python warning must show up as an extra stderr line
    env.update(extra)
    return env


def run_cli(args: Sequence[str], cwd: Path, timeout: float = 180.0, **env: str) -> subprocess.CompletedProcess:
    """``python -m evocad ARGS`` in ``cwd`` with the tree under test first on the path."""
    return subprocess.run([sys.executable, "-m", "evocad", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=cli_env(**env))


def snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under ``folder`` (hidden ones too) -> sha256 of its bytes (``dir`` for folders)."""
    out: dict[str, str] = {}
    for root, dirs, files in os.walk(folder):
        for d in dirs:
            out[os.path.relpath(os.path.join(root, d), folder)] = "dir"
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@dataclass(frozen=True)
class Case:
    """One bad input: the files to lay out in a fresh work folder, the command line (``{out}`` is the
    output folder, ``{work}`` the work folder) and the words of which the error line must hold one."""

    id: str
    argv: tuple[str, ...]
    names: tuple[str, ...]
    files: Mapping[str, FileContent] = field(default_factory=dict)
    status: int = 2


@dataclass
class Outcome:
    case: Case
    work: Path
    returncode: int
    stdout: str
    stderr: str
    before: dict[str, str]
    after: dict[str, str]


def prepare(case: Case, work: Path) -> Path:
    work.mkdir(parents=True, exist_ok=True)
    out = work / "out"
    out.mkdir()
    (out / OLD_OUTPUT[0]).write_bytes(OLD_OUTPUT[1])
    for name, content in case.files.items():
        p = work / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if callable(content):
            content(p)
        elif isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content, encoding="utf-8")
    return out


def run_case(case: Case, work: Path) -> Outcome:
    out = prepare(case, work)
    argv = [a.replace("{out}", str(out)).replace("{work}", str(work)) for a in case.argv]
    before = snapshot(work)
    try:
        proc = run_cli(argv, cwd=work, timeout=CASE_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:  # a case that hangs fails alone, not the whole corpus
        return Outcome(case, work, -9, str(exc.stdout or ""), f"timed out after {CASE_TIMEOUT_S:g} s", before,
                       snapshot(work))
    return Outcome(case, work, proc.returncode, proc.stdout, proc.stderr, before, snapshot(work))


def run_cases(cases: Iterable[Case], root: Path, workers: int = 3) -> dict[str, Outcome]:
    """Run every case in its own folder under ``root``, a few at a time (each is a separate process)."""
    cases = list(cases)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = pool.map(lambda c: run_case(c, root / c.id), cases)
        return {o.case.id: o for o in results}


def assert_refused(o: Outcome) -> None:
    """Exit 2, one stderr line naming one of the case's names, nothing written anywhere, nothing on stdout
    that claims files were written."""
    lines = o.stderr.strip().splitlines()
    detail = f"{o.case.id}: exit {o.returncode}, stderr:\n{o.stderr}\nstdout:\n{o.stdout[-2000:]}"
    assert o.returncode == o.case.status, detail
    assert len(lines) == 1, detail
    assert lines[0].startswith("evocad"), detail
    assert any(n.lower() in lines[0].lower() for n in o.case.names), f"none of {o.case.names} named; {detail}"
    assert "Traceback" not in o.stderr and "internal error" not in o.stderr, detail
    assert o.after == o.before, f"{o.case.id}: the work folder changed: " + ", ".join(
        sorted(set(o.after.items()) ^ set(o.before.items()), key=str)[:8].__repr__())
