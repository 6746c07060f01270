"""All-or-nothing output: a job's files are staged beside the output folder and swapped in together.

:func:`output_job` is the whole job's hold on its output folder: it checks the path, takes the folder's
lock (a second job into the same folder is refused at once), removes staging folders that killed jobs
left, and creates the staging folder up front (so an unwritable place is found before any work).  Every
:func:`staged_outputs` block inside it (``build --simulate`` has two) writes into that one staging
folder, and the set is committed once, at the end, by :func:`evocad.app.folder.commit` (one rename).
Used alone, :func:`staged_outputs` opens its own job.  A failed job leaves nothing behind and never
replaces an input file (``protect``).  Single files are written atomically by the exporters themselves
(:mod:`evocad.export._atomic`).  :func:`write_outputs` writes an object as STEP, 3MF, STL and JSON.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from ..errors import ExportError
from .folder import FolderLock, check_output_path, clean_stale, commit, new_staging

__all__ = ["staged_outputs", "StagedOutputs", "write_outputs", "output_job", "last_commit", "forget_commits",
           "atomic_write", "atomic_write_text"]

_ACTIVE: dict[Path, "StagedOutputs"] = {}
_COMMITTED: list[Path] = []  # what the last job of this process committed (for the interrupt message)


def last_commit() -> list[Path]:
    """The files the most recent job of this process committed (empty: nothing written yet)."""
    return list(_COMMITTED)


def forget_commits() -> None:
    """Start a new command: nothing written yet (see :func:`last_commit`)."""
    _COMMITTED.clear()


class StagedOutputs:
    """A staging folder whose files are committed to ``target`` together."""

    def __init__(self, target: Path, staging: Path):
        self.target = target
        self.staging = staging
        self.committed: list[Path] = []
        self.protect: set[str] = set()
        self.on_commit: list[Callable[[list[Path]], None]] = []  # run with the committed paths, after commit

    def path(self, name: str) -> Path:
        """Where to write output file ``name`` for now (inside the staging folder)."""
        if os.sep in name or name.startswith(".") or "\n" in name or not name.strip():
            raise ExportError(f"output name {name!r} must be a plain file name")
        return self.staging / name

    def pending(self) -> list[Path]:
        """The final paths of the files staged so far."""
        return [self.target / p.name for p in sorted(self.staging.iterdir()) if p.is_file()]


def atomic_write(path: "str | os.PathLike[str]", write: "Callable[[Path], None]") -> Path:
    """Call ``write(tmp_path)`` then move the result to ``path``; on failure no file is left behind
    (see :func:`evocad.export._atomic.atomic_output`)."""
    from ..export._atomic import atomic_output

    with atomic_output(path) as tmp:
        write(tmp)
    return Path(path)


def atomic_write_text(path: "str | os.PathLike[str]", text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


@contextlib.contextmanager
def output_job(target: "str | os.PathLike[str]", protect: Iterable["str | os.PathLike[str]"] = ()) -> Iterator[StagedOutputs]:
    """Hold output folder ``target`` for one job (see the module docs); commit its staged files on
    normal exit, discard them on any error or signal."""
    tgt = check_output_path(target)
    if tgt in _ACTIVE:
        outs = _ACTIVE[tgt]
        outs.protect |= {str(p) for p in protect}
        yield outs
        return
    _COMMITTED.clear()
    with FolderLock(tgt):
        clean_stale(tgt)
        staging = new_staging(tgt)
        outs = StagedOutputs(tgt, staging)
        outs.protect |= {str(p) for p in protect}
        _ACTIVE[tgt] = outs
        try:
            yield outs
            outs.committed = commit(staging, tgt, outs.protect, record=_COMMITTED)
            for fn in outs.on_commit:
                fn(outs.committed)
        finally:
            _ACTIVE.pop(tgt, None)
            shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def staged_outputs(target: "str | os.PathLike[str]", protect: Sequence["str | os.PathLike[str]"] = ()) -> Iterator[StagedOutputs]:
    """Stage outputs for folder ``target``: inside an :func:`output_job` for the same folder the files join
    its set; otherwise this block is a job of its own.  ``out.committed`` lists the files' final paths."""
    with output_job(target, protect) as outs:
        before = {p.name for p in outs.staging.iterdir()}
        proxy = StagedOutputs(outs.target, outs.staging)
        yield proxy
        proxy.committed = [outs.target / p.name for p in sorted(outs.staging.iterdir())
                           if p.is_file() and p.name not in before]


def write_outputs(obj: Any, outdir: str, stem: str, extra: dict[str, Any] | None = None,
                  formats: Sequence[str] = ("step", "3mf", "stl"), protect: Sequence[str] = ()) -> list[Path]:
    """Write ``obj`` as STEP, 3MF and per-material STL (and ``stem.json`` if ``extra``) into ``outdir``."""
    from ..export import export_3mf, export_step, export_stl_per_material
    from ..model import as_assembly

    asm = as_assembly(obj)
    with staged_outputs(outdir, protect=tuple(protect)) as out:
        if "step" in formats:
            export_step(asm, out.path(f"{stem}.step"))
        if "3mf" in formats:
            export_3mf(asm, out.path(f"{stem}.3mf"))
        if "stl" in formats:
            export_stl_per_material(asm, out.staging, stem=stem)
        if extra is not None:
            out.path(f"{stem}.json").write_text(json.dumps(extra, indent=2, default=_json_default) + "\n")
    return out.committed


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
