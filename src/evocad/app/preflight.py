"""Checks that run before a job does any work: input files, option ranges, and the job's size.

Everything here is cheap and (but for :func:`estimate_design`, which looks at a loaded design) uses the
standard library only, so a bad command line is answered before OCP, scipy or pyvista are imported.

The job estimate (:class:`JobEstimate`) is a linear model of what a build costs, measured on this
machine's builds (docs/reliability.md): about 410 triangles, 32 KiB of output files and 20 KiB of
memory per body (node, bar or joint), plus a 0.6 GiB base; a simulation keeps about 160 bytes per body
and frame.  Jobs beyond :data:`MAX_OUTPUT_BYTES` or :data:`MAX_MEMORY_BYTES` are refused unless the user
passes ``--force``; the message states the estimate.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import EvocadError

__all__ = ["PreflightError", "check_input_file", "check_frames", "JobEstimate", "estimate_design", "check_estimate",
           "MAX_FRAMES", "MAX_OUTPUT_BYTES", "MAX_MEMORY_BYTES", "MAX_INPUT_BYTES", "input_files",
           "BUILD_FORMATS", "check_formats"]

MAX_FRAMES = 10_000
MAX_OUTPUT_BYTES = 2 * 2**30
MAX_MEMORY_BYTES = 4 * 2**30
MAX_INPUT_BYTES = 10 * 2**20  # a design or profile file (TOML) larger than this is not a design
TRIANGLES_PER_BODY = 410
OUTPUT_BYTES_PER_BODY = 32 * 1024
MEMORY_BYTES_PER_BODY = 20 * 1024
BASE_MEMORY_BYTES = int(0.6 * 2**30)
SIM_BYTES_PER_BODY_FRAME = 160


class PreflightError(EvocadError):
    """A command line or input that cannot run; found before any work is done."""


#: the files ``evocad build --formats`` chooses from (all by default; NAME.report.json is always written):
#: format -> what it writes
BUILD_FORMATS = {
    "step": "NAME.step",
    "3mf": "NAME.3mf",
    "stl": "NAME_MATERIAL.stl (one per material)",
    "json": "NAME.layout.json",
    "html": "NAME.report.html",
}


def check_formats(formats: "str | Any") -> tuple[str, ...]:
    """The build formats named by ``formats`` (a comma-separated string or a sequence of names), in
    :data:`BUILD_FORMATS` order; raises :class:`PreflightError` naming the valid ones."""
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    names = [str(f).strip().lower() for f in items]
    names = [f for f in names if f]
    bad = [f for f in names if f not in BUILD_FORMATS]
    if bad or not names:
        what = f"unknown format(s) {', '.join(repr(f) for f in bad)}" if bad else "no format given"
        raise PreflightError(f"{what}; valid formats: {', '.join(BUILD_FORMATS)} (comma-separated)")
    return tuple(f for f in BUILD_FORMATS if f in names)


def check_input_file(raw: "str | os.PathLike[str]", what: str = "design file", suffixes: tuple[str, ...] = (".toml",),
                     max_bytes: int | None = MAX_INPUT_BYTES) -> Path:
    """``raw`` as a path to an existing, readable regular file with one of ``suffixes`` (any if empty)."""
    text = os.fspath(raw)
    if not text.strip():
        raise PreflightError(f"the {what} path is empty")
    p = Path(text)
    if not p.exists():
        raise PreflightError(f"{what} not found: {text}")
    if not p.is_file():
        raise PreflightError(f"{what} {text} is not a file")
    if suffixes and p.suffix.lower() not in suffixes:
        raise PreflightError(f"{what} {text} must be a {' or '.join(suffixes)} file")
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise PreflightError(f"cannot read {what} {text}: {exc.strerror or exc}") from None
    if max_bytes is not None and size > max_bytes:
        raise PreflightError(f"{what} {text} is {size / 2**20:.1f} MiB, more than the {max_bytes / 2**20:.0f} MiB a "
                             "TOML file may have")
    return p


def check_frames(frames: Any, option: str = "--frames") -> int | None:
    """``frames`` if it is ``None`` or an integer 2..:data:`MAX_FRAMES`."""
    if frames is None:
        return None
    if isinstance(frames, bool) or not isinstance(frames, int) or not 2 <= frames <= MAX_FRAMES:
        raise PreflightError(f"{option} {frames} is out of range: give 2..{MAX_FRAMES} trajectory frames")
    return frames


@dataclass(frozen=True)
class JobEstimate:
    """What a build (and optional simulation) is expected to cost; the model is in the module docs."""

    bodies: int
    triangles: int
    output_bytes: int
    memory_bytes: int

    def describe(self) -> str:
        return (f"{self.bodies:,} bodies, {self.triangles:,} triangles, {_size(self.output_bytes)} of files, "
                f"{_size(self.memory_bytes)} of memory")


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover


def estimate_bodies(design: Any) -> int:
    """Nodes + bars + joints of a design, from its grid or its bar count (no layout is solved)."""
    if design.kind == "surface":
        nx, ny = design.grid.cells
        nodes = (nx + 1) * (ny + 1)
        bars = nx * (ny + 1) + ny * (nx + 1)
        return nodes + bars + 2 * bars
    bars = int(design.curve_bars or 1)
    return bars + max(bars - 1, 0)


def estimate_design(design: Any, frames: int | None = None, simulate: bool = False) -> JobEstimate:
    bodies = estimate_bodies(design)
    tri = bodies * TRIANGLES_PER_BODY
    out = bodies * OUTPUT_BYTES_PER_BODY
    mem = BASE_MEMORY_BYTES + bodies * MEMORY_BYTES_PER_BODY
    if simulate:
        f = frames or design.simulation.get("frames", 25)
        out += bodies * f * SIM_BYTES_PER_BODY_FRAME // 2
        mem += bodies * f * SIM_BYTES_PER_BODY_FRAME
    return JobEstimate(bodies, tri, out, mem)


def check_estimate(est: JobEstimate, force: bool = False) -> JobEstimate:
    """Refuse a job beyond the documented limits unless ``force``; the message states the estimate."""
    if force:
        return est
    over = []
    if est.output_bytes > MAX_OUTPUT_BYTES:
        over.append(f"{_size(MAX_OUTPUT_BYTES)} of files")
    if est.memory_bytes > MAX_MEMORY_BYTES:
        over.append(f"{_size(MAX_MEMORY_BYTES)} of memory")
    if over:
        raise PreflightError(f"this job is estimated at {est.describe()}, beyond the limit of {' and '.join(over)} "
                             "(docs/reliability.md); use fewer cells or bars, or pass --force")
    return est


def input_files(design: Any) -> list[str]:
    """Every file a loaded design read (design, profile, mesh): outputs must never replace them."""
    return list(getattr(design, "inputs", ()) or ())


def output_names(name: str, materials: "Any" = ("rigid", "expanding"), *, build: bool = True, simulate: bool = False,
                 methods: "tuple[str, ...]" = (), formats: "tuple[str, ...]" = tuple(BUILD_FORMATS)) -> set[str]:
    """The file names a job for design ``name`` writes (STL per material, simulation files, ...);
    ``formats``: the build files chosen (:data:`BUILD_FORMATS`)."""
    names: set[str] = set()
    if build:
        names.add(f"{name}.report.json")
        exts = {"step": ".step", "3mf": ".3mf", "json": ".layout.json", "html": ".report.html"}
        names |= {f"{name}{exts[f]}" for f in formats if f in exts}
        if "stl" in formats:
            names |= {f"{name}_{m}.stl" for m in materials}
    if simulate:
        names |= {f"{name}.sim.npz", f"{name}.sim.json", f"{name}.png", f"{name}.gif"}
    for m in methods:
        names |= {f"{name}.{m}.layout.json", f"{name}.{m}.report.json", f"{name}.methods.json"}
    return names


def check_inputs_spared(target: Path, names: "set[str]", inputs: "Any") -> None:
    """Refuse, before any work, a job whose outputs (``names`` in folder ``target``) would replace one
    of the files it reads (``inputs``)."""
    would = {os.path.realpath(os.path.join(target, n)): n for n in names}
    for f in inputs:
        hit = would.get(os.path.realpath(f))
        if hit is not None:
            raise PreflightError(f"refusing to overwrite input file {f}: the output {hit} has its name; choose "
                                 "another output folder or rename the design")
