"""Design files: TOML data describing a target and how to make it.  Nothing in a design file executes.

::

    name = "sine_grid"
    profile = "connex-hydrogel"          # bundled profile name or a path (relative to this file); optional
    description = "..."                   # optional
    [target]
    surface = "4*sin(2*pi*x/40)"         # z = f(x, y) in mm (whitelisted expression); or
    # mesh = "target.obj"                # OBJ/STL/PLY height-field patch, path relative to this file; or
    # curve = [[x, y], ...]              # target polyline (2D or 3D) with
    # initial = [[x, y], ...]            # the printed polyline (flat)
    [grid]                               # surfaces only
    size = [80.0, 80.0]                  # mm, the flat extent
    cells = [8, 8]
    [alignment]
    method = "sectional"                 # surfaces: "sectional" | "conformal" | "length"
    # curves: bars = 40 (or bar_length = 6.0 mm), scale = "as-given" | "match-length", resample = true
    [layout]                             # all optional
    node_arm = 1.67                      # mm, node centre to the joint flange
    stretch = "auto"                     # "auto" | "linear" | "ring" | "none": primitives allowed
    strict = false                       # true: any infeasible element is an error
    shrink_tolerance = 0.216             # mm of shrink carried as a residual before it is infeasible
                                         # (default: half the linear stretch step, the stretch quantum)
    column = "real"                      # Table 1 column the joints are calibrated from
    twist_warning = 2.0                  # deg of implied bar twist before a warning
    [simulation]                         # optional, read by evocad simulate / simulate()
    frames = 25                          # trajectory frames (>= 2); the command line's --frames wins
    final_fraction = 0.999               # the last frame's time is when this activation is reached

:func:`load_design` validates all of it and raises :class:`~evocad.errors.DesignError` naming the key.
"""

from __future__ import annotations

import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .errors import DesignError, EvocadError
from .profile import Profile, load_profile

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Design", "LayoutOptions", "load_design", "check_name"]

# always fullmatch ('$' would let "small\n" through); first and last characters a letter or digit, so the
# exporters' file-name cleaning (export._common.safe_name) leaves every valid name unchanged
_NAME = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9_.-]{0,62}[A-Za-z0-9])?")
_TOP_KEYS = {"name", "profile", "description", "target", "grid", "alignment", "layout", "simulation"}
_SECTION_KEYS = {
    "target": {"surface", "mesh", "curve", "initial"},
    "grid": {"size", "cells"},
    "alignment": {"method", "bars", "bar_length", "scale", "resample", "regularization"},
    "layout": {"node_arm", "stretch", "strict", "shrink_tolerance", "column", "twist_warning"},
    "simulation": {"frames", "final_fraction"},
}


@dataclass
class LayoutOptions:
    """Layout solver options (see the module docs for the keys)."""

    node_arm: float | None = None
    stretch: str = "auto"
    strict: bool = False
    shrink_tolerance: float | None = None  # None: half the linear stretch step (0.216 mm by default)
    column: str = "real"
    twist_warning: float = 2.0


@dataclass
class Design:
    """A validated design.  ``kind`` is ``"surface"`` or ``"curve"``."""

    name: str
    kind: str
    profile: Profile
    target: Any  # SurfaceTarget | CurveTarget
    method: str
    grid: Any = None  # FlatGrid for surfaces
    curve_bars: int | None = None
    curve_scale: str = "as-given"
    curve_resample: bool = True
    regularization: float = 1e-3
    layout: LayoutOptions = field(default_factory=LayoutOptions)
    simulation: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    source: str | None = None
    raw: dict[str, Any] = field(default_factory=dict)
    inputs: tuple[str, ...] = ()  # every file read: design, profile, mesh (outputs must never replace them)

    def with_method(self, method: str) -> "Design":
        """The same design aligned with another method."""
        from dataclasses import replace

        if self.kind != "surface":
            raise DesignError("only surface designs have alternative alignment methods", key="alignment.method")
        from .target import METHODS

        if method not in METHODS:
            raise DesignError(f"unknown alignment method {method!r}; use one of {', '.join(METHODS)}", key="alignment.method")
        raw = dict(self.raw)
        raw["alignment"] = {**raw.get("alignment", {}), "method": method}
        return replace(self, method=method, raw=raw)


def check_name(name: Any, key: str = "name", src: str | None = None) -> str:
    """``name`` if it is a valid output name (1-64 ASCII letters, digits, '_', '.', '-', starting and ending
    with a letter or digit, matched in full); else a :class:`DesignError` naming ``key``.  Every output file name
    derives from it, so it is checked here once, never cleaned later."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        shown = repr(name) if len(repr(name)) <= 70 else repr(name)[:67] + "..."
        raise _err(f"must be 1-64 letters, digits, '_', '.' or '-', starting and ending with a letter or digit (it "
                   f"names the output files), got {shown}", key, src)
    return name


def _err(msg: str, key: str, src: str | None) -> DesignError:
    return DesignError(msg, key=key, source=src)


def _num(v: Any, key: str, src: str | None, lo: float | None = None, hi: float | None = None, lo_open: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(f"must be a number, got {v!r}", key, src)
    try:
        x = float(v)
    except OverflowError:  # a 1000-digit integer
        raise _err("is too large: must be a finite number (< 1.8e308)", key, src) from None
    if not math.isfinite(x):
        raise _err(f"must be finite, got {v!r}", key, src)
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise _err(f"{x:g} is out of range: must be {'>' if lo_open else '>='} {lo:g}", key, src)
    if hi is not None and x > hi:
        raise _err(f"{x:g} is out of range: must be <= {hi:g}", key, src)
    return x


def _int(v: Any, key: str, src: str | None, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(f"must be an integer, got {v!r}", key, src)
    if not lo <= v <= hi:
        raise _err(f"{v} is out of range: must be {lo}..{hi}", key, src)
    return v


def _pair(v: Any, key: str, src: str | None, kind: str) -> tuple[Any, Any]:
    if not isinstance(v, list) or len(v) != 2:
        raise _err(f"must be a list of two {kind}s, got {v!r}", key, src)
    return v[0], v[1]


def load_design(path_or_dict: "str | os.PathLike[str] | Mapping[str, Any]", *, base_dir: "str | os.PathLike[str] | None" = None,
                force: bool = False) -> Design:
    """Read and validate a design file (TOML) or an equivalent dict.

    Relative paths inside (profile, mesh) resolve against the design file's folder (or ``base_dir`` for
    dicts, default the current folder).  Every error is a :class:`DesignError` naming the file and key.
    ``force`` lifts the size limits (:data:`evocad.target.MAX_MESH_FACES`).
    """
    if isinstance(path_or_dict, bool) or not isinstance(path_or_dict, (str, os.PathLike, Mapping)):
        raise DesignError(f"load_design takes a design file path or a dict, got {type(path_or_dict).__name__}")
    if isinstance(path_or_dict, str) and not path_or_dict.strip():
        raise DesignError("load_design takes a design file path or a dict, got an empty string")
    try:
        return _load_design(path_or_dict, base_dir=base_dir, force=force)
    except DesignError as exc:
        if exc.source is None and not isinstance(path_or_dict, Mapping):
            raise DesignError(str(exc), source=str(path_or_dict)) from None
        raise


def _load_design(path_or_dict: "str | os.PathLike[str] | Mapping[str, Any]", *, base_dir: "str | os.PathLike[str] | None" = None,
                 force: bool = False) -> Design:
    raw, src, base = _read_raw(path_or_dict, base_dir)
    _check_keys(raw, src)
    name, description = _name_and_description(raw, src)
    if "target" not in raw:
        raise _err("missing table: give surface, mesh, or curve + initial", "target", src)
    tgt = raw["target"]
    given = [k for k in ("surface", "mesh", "curve") if k in tgt]
    if len(given) != 1:
        raise _err(f"give exactly one of surface, mesh or curve (got {', '.join(given) or 'none'})", "target", src)
    # a surface target is checked before the profile is loaded (loading it fits its kinetics: scipy)
    surface = None if "curve" in tgt else _surface_parts(raw, base, src, force)
    profile = _profile(raw.get("profile"), base, src)
    opts = _layout_options(raw.get("layout", {}), profile, src)
    sim = _simulation_options(raw.get("simulation", {}), src)
    mesh = tgt.get("mesh")
    mesh_path = (mesh if os.path.isabs(mesh) else str(base / mesh)) if isinstance(mesh, str) and mesh else None
    common = dict(layout=opts, simulation=dict(sim), description=description, source=src, raw=_normalized(raw, src),
                  inputs=_inputs(src, profile, mesh_path))
    if surface is None:
        return _curve_design(raw, name, profile, src, common)
    grid, method, reg, target = surface
    return Design(name, "surface", profile, target, method, grid=grid, regularization=reg, **common)


def _inputs(*paths: Any) -> tuple[str, ...]:
    """The absolute paths of the files among ``paths`` (a Profile counts as its file)."""
    out = []
    for p in paths:
        p = getattr(p, "source", p)
        if isinstance(p, (str, os.PathLike)) and os.path.isfile(p):
            out.append(os.path.abspath(p))
    return tuple(out)


def _read_raw(path_or_dict: "str | os.PathLike[str] | Mapping[str, Any]",
              base_dir: "str | os.PathLike[str] | None") -> tuple[dict[str, Any], str | None, Path]:
    """The design as a dict, its source file (None for dicts) and the folder relative paths resolve in."""
    if isinstance(path_or_dict, Mapping):
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        return dict(path_or_dict), None, base
    p = Path(path_or_dict)
    src = str(p)
    if p.suffix.lower() != ".toml":  # refused before reading: a design is a TOML data file
        raise DesignError(f"design files are TOML and end in '.toml'; refusing to read {str(p)!r}")
    if not p.is_file():
        raise DesignError(f"design file not found: {p}")
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"not valid TOML: {exc}", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError(f"cannot read design file: {exc}", source=src) from None
    base = p.resolve().parent if base_dir is None else Path(base_dir)
    return raw, src, base


def _check_keys(raw: Mapping[str, Any], src: str | None) -> None:
    """Every top-level key and every key of a known table must be one the format defines."""
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise _err(f"unknown key(s) {', '.join(sorted(unknown))}; valid: {', '.join(sorted(_TOP_KEYS))}", sorted(unknown)[0], src)
    for sec, keys in _SECTION_KEYS.items():
        if sec in raw:
            if not isinstance(raw[sec], Mapping):
                raise _err(f"must be a table, got {type(raw[sec]).__name__}", sec, src)
            extra = set(raw[sec]) - keys
            if extra:
                raise _err(f"unknown key(s) {', '.join(sorted(extra))}; valid: {', '.join(sorted(keys))}", f"{sec}.{sorted(extra)[0]}", src)


def _name_and_description(raw: Mapping[str, Any], src: str | None) -> tuple[str, str]:
    if "name" not in raw:
        raise _err("missing: every design needs a name (letters, digits, _ . -)", "name", src)
    name = raw["name"]
    check_name(name, "name", src)
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise _err("must be a string", "description", src)
    return name, description


def _profile(prof_ref: Any, base: Path, src: str | None) -> Profile:
    """The design's profile: the default, a bundled name, or a .toml path relative to ``base``."""
    try:
        if prof_ref is None:
            return load_profile()
        if isinstance(prof_ref, str):
            cand = Path(prof_ref)
            if prof_ref.endswith(".toml") or "/" in prof_ref or os.sep in prof_ref or "." in prof_ref:
                if cand.suffix.lower() != ".toml":
                    raise _err(f"must be a bundled profile name or a path to a .toml profile file, got {prof_ref[:80]!r}",
                               "profile", src)
                cand = cand if cand.is_absolute() else base / cand
                return load_profile(cand)
            return load_profile(prof_ref)
        raise _err(f"must be a profile name or a path, got {prof_ref!r}", "profile", src)
    except DesignError:
        raise
    except EvocadError as exc:
        raise _err(str(exc), "profile", src) from None


def _layout_options(lay: Mapping[str, Any], profile: Profile, src: str | None) -> LayoutOptions:
    """The ``[layout]`` table, validated."""
    opts = LayoutOptions()
    if "node_arm" in lay:
        opts.node_arm = _num(lay["node_arm"], "layout.node_arm", src, profile.bar.node_diameter / 2, 1000.0)
    if "stretch" in lay:
        if lay["stretch"] not in ("auto", "linear", "ring", "none"):
            raise _err(f"must be 'auto', 'linear', 'ring' or 'none', got {lay['stretch']!r}", "layout.stretch", src)
        opts.stretch = lay["stretch"]
    if "strict" in lay:
        if not isinstance(lay["strict"], bool):
            raise _err(f"must be true or false, got {lay['strict']!r}", "layout.strict", src)
        opts.strict = lay["strict"]
    if "shrink_tolerance" in lay:
        opts.shrink_tolerance = _num(lay["shrink_tolerance"], "layout.shrink_tolerance", src, 0.0, 100.0, lo_open=False)
    if "column" in lay:
        if lay["column"] not in ("real", "expected"):
            raise _err(f"must be 'real' or 'expected', got {lay['column']!r}", "layout.column", src)
        opts.column = lay["column"]
    if "twist_warning" in lay:
        opts.twist_warning = _num(lay["twist_warning"], "layout.twist_warning", src, 0.0, 180.0)
    return opts


def _simulation_options(sim_raw: Mapping[str, Any], src: str | None) -> dict[str, Any]:
    """The ``[simulation]`` table, validated."""
    sim: dict[str, Any] = {}
    if "frames" in sim_raw:
        sim["frames"] = _int(sim_raw["frames"], "simulation.frames", src, 2, 10000)
    if "final_fraction" in sim_raw:
        ff = _num(sim_raw["final_fraction"], "simulation.final_fraction", src, 0.0, 0.999999)
        sim["final_fraction"] = ff
    return sim


def _curve_design(raw: Mapping[str, Any], name: str, profile: Profile, src: str | None,
                  common: dict[str, Any]) -> Design:
    """A curve design: the target and initial polylines and how many bars the chain gets."""
    import numpy as np

    from .target import CurveTarget

    tgt, al = raw["target"], raw.get("alignment", {})
    if "grid" in raw:
        raise _err("a curve design has no grid (its bars come from [alignment] bars or bar_length)", "grid", src)
    if "initial" not in tgt:
        raise _err("a curve target needs the printed curve: initial = [[x, y], ...]", "target.initial", src)
    curve = CurveTarget.from_points(tgt["curve"], tgt["initial"])
    method = al.get("method", "chord-length")
    if method not in ("chord-length", "arc-length"):
        raise _err(f"curves align by 'chord-length' normalization, got {method!r}", "alignment.method", src)
    resample = al.get("resample", True)
    if not isinstance(resample, bool):
        raise _err(f"must be true or false, got {resample!r}", "alignment.resample", src)
    scale = al.get("scale", "as-given")
    if scale not in ("as-given", "match-length"):
        raise _err(f"must be 'as-given' or 'match-length', got {scale!r}", "alignment.scale", src)
    if not resample:
        if len(curve.target) != len(curve.initial):
            raise _err(f"with resample = false the curve and the initial curve need the same number of points "
                       f"({len(curve.target)} vs {len(curve.initial)})", "target.initial", src)
        bars = len(curve.initial) - 1
    elif "bars" in al and "bar_length" in al:
        raise _err("give bars or bar_length, not both", "alignment.bars", src)
    elif "bars" in al:
        bars = _int(al["bars"], "alignment.bars", src, 1, 10000)
    else:
        bl = _num(al.get("bar_length", 8.0), "alignment.bar_length", src, profile.resolution, 10000.0)
        total = float(np.linalg.norm(np.diff(curve.initial, axis=0), axis=1).sum())
        bars = max(1, int(round(total / bl)))
    return Design(name, "curve", profile, curve, "chord-length", curve_bars=bars, curve_scale=scale,
                  curve_resample=resample, **common)


def _surface_parts(raw: Mapping[str, Any], base: Path, src: str | None, force: bool = False) -> tuple[Any, str, float, Any]:
    """A surface design's flat grid, alignment method, regularization and target surface."""
    from .target import METHODS, FlatGrid

    tgt, al = raw["target"], raw.get("alignment", {})
    if "initial" in tgt:
        raise _err("initial belongs to curve targets only", "target.initial", src)
    if "grid" not in raw:
        raise _err("missing table: surface targets need size = [w, h] and cells = [nx, ny]", "grid", src)
    g = raw["grid"]
    for k in ("size", "cells"):
        if k not in g:
            raise _err("missing", f"grid.{k}", src)
    w, h = _pair(g["size"], "grid.size", src, "number")
    W = _num(w, "grid.size[0]", src, 0.0, 10000.0)
    H = _num(h, "grid.size[1]", src, 0.0, 10000.0)
    cx, cy = _pair(g["cells"], "grid.cells", src, "integer")
    nx = _int(cx, "grid.cells[0]", src, 1, 200)
    ny = _int(cy, "grid.cells[1]", src, 1, 200)
    grid = FlatGrid((W, H), (nx, ny))
    method = al.get("method", "sectional")
    if method not in METHODS:
        raise _err(f"unknown alignment method {method!r}; use one of {', '.join(METHODS)}", "alignment.method", src)
    reg = _num(al.get("regularization", 1e-3), "alignment.regularization", src, 0.0, 1.0)
    for k in ("bars", "bar_length", "scale", "resample"):
        if k in al:
            raise _err("applies to curve designs only", f"alignment.{k}", src)
    return grid, method, reg, _surface_target(tgt, (W, H), base, src, force)


def _surface_target(tgt: Mapping[str, Any], size: tuple[float, float], base: Path, src: str | None,
                    force: bool = False) -> Any:
    """The target surface: a whitelisted expression (checked finite and in range over the grid) or a mesh
    file (``force``: without the triangle limit)."""
    from .expr import compile_expression
    from .target import MAX_MESH_FACES, SurfaceTarget, load_mesh

    W, H = size
    if "surface" in tgt:
        expr = compile_expression(tgt["surface"], key="target.surface")
        target = SurfaceTarget.from_expression(expr, (W, H))
        target.check_over((W, H), key="target.surface")
        return target
    mref = tgt["mesh"]
    if not isinstance(mref, str) or not mref:
        raise _err(f"must be a file path, got {mref!r}", "target.mesh", src)
    mp = Path(mref)
    mp = mp if mp.is_absolute() else base / mp
    mesh = load_mesh(mp, key="target.mesh", max_faces=None if force else MAX_MESH_FACES)
    return SurfaceTarget.from_mesh(mesh, mp.name, key="target.mesh")


def _normalized(raw: Mapping[str, Any], src: str | None) -> dict[str, Any]:
    """A JSON-ready copy of the design as read (for the layout file)."""
    out = {k: v for k, v in raw.items()}
    if src:
        out["source"] = src
    return out
