"""All-or-nothing output: files are written into a staging folder and moved into place only on success.

A failed job leaves neither partial files nor an empty output folder behind, and never touches a file
it was not asked to write.  (Single files are written atomically by the exporters themselves:
:mod:`evocad.export._atomic`.)  :func:`write_outputs` writes an object as STEP, 3MF, STL and JSON this way.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from ..errors import ExportError

__all__ = ["staged_outputs", "StagedOutputs", "write_outputs", "atomic_write", "atomic_write_text"]


class StagedOutputs:
    """A staging folder whose files are committed to ``target`` together."""

    def __init__(self, target: Path, staging: Path):
        self.target = target
        self.staging = staging
        self.committed: list[Path] = []

    def path(self, name: str) -> Path:
        """Where to write output file ``name`` for now (inside the staging folder)."""
        if os.sep in name or name.startswith("."):
            raise ExportError(f"output name {name!r} must be a plain file name")
        return self.staging / name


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
def staged_outputs(target: "str | os.PathLike[str]", protect: tuple["str | os.PathLike[str]", ...] = ()) -> Iterator[StagedOutputs]:
    """Stage outputs for folder ``target``; commit every file on normal exit, discard all on error.

    ``protect`` lists input files: committing refuses to replace any of them.
    """
    tgt = Path(target)
    if tgt.exists() and not tgt.is_dir():
        raise ExportError(f"output {tgt} exists and is not a folder")
    # stage beside the nearest folder that exists; the output folder (and missing parents) appear only
    # when the job has succeeded
    anchor = (tgt.parent if str(tgt.parent) else Path(".")).resolve()
    while not anchor.exists():
        anchor = anchor.parent
    if not anchor.is_dir():
        raise ExportError(f"cannot create output folder {tgt}: {anchor} is not a folder")
    staging = Path(tempfile.mkdtemp(prefix=f".{tgt.name or 'out'}.staging.", dir=anchor))
    outs = StagedOutputs(tgt, staging)
    try:
        yield outs
        protected = {Path(p).resolve() for p in protect}
        files = sorted(p for p in staging.iterdir() if p.is_file())
        for f in files:
            if (tgt.resolve() / f.name) in protected:
                raise ExportError(f"refusing to overwrite input file {tgt / f.name}")
        tgt.mkdir(parents=True, exist_ok=True)
        for f in files:
            os.replace(f, tgt / f.name)
            outs.committed.append(tgt / f.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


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
