"""The import contract (docs/architecture.md): imports run down the layers, never up, and no package
depends on itself through others.

Every module under ``src/evocad`` is parsed with :mod:`ast` (nothing is imported); every ``import`` and
``from ... import`` counts, at module level and inside functions alike, relative imports resolved, plus
``importlib.import_module("...")`` with a literal name.  Layers, from the top:

    app         evocad.app.*, the package root ``evocad`` (lazy public re-exports), ``evocad.__main__``
    output      render, viewer, export
    solvers     simulation, layout, align
    parts       assembly, primitives, design (+ model, chain, coupon, target)
    base        physics, geometry, profile, errors, expr, metrics

A module may import its own layer or the ones below.  On top of that: ``physics`` imports only
``profile`` and ``errors`` (and numpy / scipy); the joint kinematics are the physics core's, so no module
outside ``evocad.layout`` imports ``evocad.layout.kinematics``; and the graph between packages (the
units below) has no cycle.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
ROOT = "evocad"

LAYERS = ("base", "parts", "solvers", "output", "app")  # bottom to top

#: unit (a top-level package or module of evocad) -> layer.  A new top-level module must be added here.
UNITS = {
    "app": "app", "__main__": "app", "": "app",  # "" is the package root evocad/__init__.py
    "render": "output", "viewer": "output", "export": "output",
    "simulation": "solvers", "layout": "solvers", "align": "solvers",
    "assembly": "parts", "primitives": "parts", "design": "parts", "model": "parts", "chain": "parts",
    "coupon": "parts", "target": "parts",
    "prototype_cache": "parts",  # the on-disk cache of prototype B-reps and meshes (assembly, export use it)
    "_lazy": "base",  # lazy module attributes of the package root and app.lab
    "_build123d": "base",  # build123d imported without scikit-learn (every module that needs build123d)
    "_memory": "base",  # freed heap back to the system between a big build's stages
    "_notebook": "base",  # the Jupyter display mixin of layouts and primitives (see PRESENTATION_HOOKS)
    "physics": "base", "geometry": "base", "profile": "base", "errors": "base", "expr": "base", "metrics": "base",
}

#: what the physics core may import (besides itself and third-party packages)
PHYSICS_MAY_IMPORT = {"profile", "errors"}

#: names every module may take from the package root: metadata, not a dependency on the app layer
ROOT_METADATA = {"__version__"}

#: presentation hooks: ``_repr_html_`` on data classes (layouts, primitives) is drawn by the output layer,
#: imported only when a notebook asks for the picture (as pandas and trimesh do); nothing else may go up.
PRESENTATION_HOOKS = {("evocad._notebook", "evocad.export.html")}

#: TEMPORARY: imports allowed to break the contract for now, each with its reason.  Empty since the physics
#: core merged; keep it empty.
TEMPORARY: set[tuple[str, str]] = set()


# --------------------------------------------------------------------------------------------------
# the import graph
# --------------------------------------------------------------------------------------------------


def module_names(src: Path = SRC) -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    out = {}
    for f in sorted((src / ROOT).rglob("*.py")):
        parts = list(f.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str, path: Path, known: set[str]) -> list[tuple[str, set[str]]]:
    """(imported evocad module, names taken from it) for every import in ``path`` (any depth)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found: list[tuple[str, set[str]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, set()) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_package, node)
            names = {a.name for a in node.names}
            plain = {n for n in names if f"{base}.{n}" not in known}  # names, not submodules
            found += [(f"{base}.{n}", set()) for n in sorted(names - plain)]
            if plain:
                found.append((base, plain))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            found.append((node.args[0].value, set()))
    return [(m, n) for m, n in found if m == ROOT or m.startswith(ROOT + ".")]


def import_graph(src: Path = SRC) -> dict[str, set[str]]:
    """importing module -> imported evocad modules (imports of metadata from the root left out)."""
    mods = module_names(src)
    known = set(mods)
    graph: dict[str, set[str]] = {}
    for m, path in mods.items():
        deps = set()
        for target, names in imports_of(m, path, known):
            if target == ROOT and names and names <= ROOT_METADATA:
                continue
            deps.add(target)
        deps.discard(m)
        graph[m] = deps
    return graph


# --------------------------------------------------------------------------------------------------
# the rules
# --------------------------------------------------------------------------------------------------


def unit_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one unit (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def violations(graph: dict[str, set[str]], units: dict[str, str] = UNITS,
               allowed: set[tuple[str, str]] = frozenset()) -> list[str]:
    """Every broken rule, one line each: importing module, imported module, rule."""
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    out = []
    unit_edges: dict[str, set[str]] = {}
    for a in sorted(graph):
        ua = unit_of(a)
        if ua not in units:
            out.append(f"{a}: unit {ua!r} has no layer; add it to UNITS in tests/test_architecture.py "
                       "(and to docs/architecture.md)")
            continue
        for b in sorted(graph[a]):
            ub = unit_of(b)
            if ub not in units:
                continue  # reported as an importer of its own (or not a module of the package)
            if (a, b) in allowed:
                continue
            la, lb = units[ua], units[ub]
            if rank[lb] > rank[la]:
                out.append(f"{a} imports {b}: layer '{la}' ({ua}) may not import the higher layer '{lb}' ({ub})")
            if ua == "physics" and ub not in PHYSICS_MAY_IMPORT | {"physics"}:
                out.append(f"{a} imports {b}: physics may import only {', '.join(sorted(PHYSICS_MAY_IMPORT))}")
            if b.startswith(f"{ROOT}.layout.kinematics") and ua != "layout":
                out.append(f"{a} imports {b}: joint kinematics belong to evocad.physics; only evocad.layout "
                           "may still use layout.kinematics")
            if ua != ub:
                unit_edges.setdefault(ua, set()).add(ub)
    for comp in _cycles(unit_edges):
        links = [f"{a} -> {b}" for a in comp for b in sorted(unit_edges.get(a, ())) if b in comp]
        names = ", ".join(u or ROOT for u in comp)
        out.append(f"import cycle between packages {names}: {'; '.join(links)} (no cycles between packages)")
    return out


# --------------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------------


def test_the_package_keeps_its_import_contract():
    graph = import_graph()
    assert len(graph) > 40, "the source tree was not found"
    bad = violations(graph, allowed=TEMPORARY | PRESENTATION_HOOKS)
    assert not bad, "import contract broken:\n" + "\n".join(bad)


def test_temporary_exemptions_are_still_needed():
    """An exemption whose import is gone must leave the TEMPORARY list."""
    graph = import_graph()
    stale = [f"{a} -> {b}" for a, b in sorted(TEMPORARY) if b not in graph.get(a, set())]
    assert not stale, "remove from TEMPORARY (the import is gone): " + ", ".join(stale)


def test_function_level_and_relative_imports_are_seen():
    graph = import_graph()
    # app/simulate_job.py imports the renderer inside a function, relatively
    assert "evocad.render" in graph["evocad.app.simulate_job"]
    assert "evocad.app.pipeline" in graph["evocad.app.build"]
    # `from ..simulation import simulate`: a function taken from a package counts as the package
    assert "evocad.simulation" in graph["evocad.app.simulate_job"]


def test_a_violating_graph_fails_naming_importer_imported_and_rule():
    graph = {
        "evocad.physics.joint": {"evocad.layout.model", "evocad.profile"},
        "evocad.layout.model": {"evocad.app.pipeline"},
        "evocad.render.writers": {"evocad.export.step"},
        "evocad.export.step": {"evocad.render.scene"},
        "evocad.design": {"evocad.align.surface"},
        "evocad.chain": {"evocad.layout.kinematics"},
        "evocad.newthing": set(),
        "evocad.app.pipeline": {"evocad.layout.model"},
    }
    bad = violations(graph)
    text = "\n".join(bad)
    assert "evocad.physics.joint imports evocad.layout.model: layer 'base' (physics) may not import the higher " \
           "layer 'solvers' (layout)" in text
    assert "evocad.physics.joint imports evocad.layout.model: physics may import only errors, profile" in text
    assert "evocad.physics.joint imports evocad.profile" not in text
    assert "evocad.layout.model imports evocad.app.pipeline: layer 'solvers' (layout) may not import" in text
    assert "evocad.design imports evocad.align.surface: layer 'parts' (design)" in text
    assert "evocad.chain imports evocad.layout.kinematics: joint kinematics belong to evocad.physics" in text
    assert "unit 'newthing' has no layer" in text
    cycles = [b for b in bad if b.startswith("import cycle")]
    assert any("export, render" in c and "render -> export" in c and "export -> render" in c for c in cycles), cycles
    assert any("app, layout" in c for c in cycles), cycles  # layout -> app -> layout
    # and an exemption silences exactly its own pair
    rest = violations(graph, allowed={("evocad.chain", "evocad.layout.kinematics")})
    assert not any(r.startswith("evocad.chain ") for r in rest)
    assert len(rest) == len(bad) - 2  # chain broke two rules (layer and kinematics)


def test_resolving_relative_imports(tmp_path):
    pkg = tmp_path / ROOT
    (pkg / "layout").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .model import Body\n__version__ = '0'\n")
    (pkg / "model.py").write_text("class Body: ...\n")
    (pkg / "layout" / "__init__.py").write_text("from . import grid\nfrom .. import __version__\n")
    (pkg / "layout" / "grid.py").write_text(
        "def f():\n    from ..model import Body\n    from . import helper\n    import importlib\n"
        "    importlib.import_module('evocad.app.cli')\n")
    (pkg / "layout" / "helper.py").write_text("")
    g = import_graph(tmp_path)
    assert g["evocad"] == {"evocad.model"}
    assert g["evocad.layout"] == {"evocad.layout.grid"}  # the root's __version__ is metadata
    assert g["evocad.layout.grid"] == {"evocad.model", "evocad.layout.helper", "evocad.app.cli"}


def test_simulate_is_always_the_function():
    """The README's ``simulate(layout)``: the simulator package is ``evocad.simulation``, so importing from
    it first cannot shadow the function (a fresh interpreter, where the order of imports is real)."""
    code = ("import evocad.simulation\nfrom evocad.simulation import Trajectory\nfrom evocad import simulate\n"
            "assert callable(simulate) and simulate.__module__ == 'evocad.simulation', simulate\n"
            "import evocad\nassert evocad.simulate is simulate\nprint('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(SRC)})
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_readme_simulate_layout():
    """``simulate(layout)`` from the README on a small curve, after importing from the subpackage."""
    from evocad.simulation import Trajectory  # noqa: F401 - the import that used to shadow the function
    from evocad import load_design, simulate, solve_layout

    design = load_design({"name": "arc", "target": {"curve": [[0, 0], [20, 6], [40, 0]], "initial": [[0, 0], [40, 0]]},
                          "alignment": {"bars": 4}})
    traj = simulate(solve_layout(design), frames=3)
    assert isinstance(traj, Trajectory)
    assert len(traj.times) == 3 and traj.metrics["final"]["rms_mm"] >= 0


def test_no_module_is_named_like_the_simulate_function():
    """A module ``evocad.simulate`` would replace the function ``evocad.simulate`` once imported."""
    assert "evocad.simulate" not in module_names()


def test_console_script_points_at_the_app_cli():
    """``[project.scripts] evocad`` names a callable that exists (the CLI moved to evocad.app.cli)."""
    import importlib

    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    meta = tomllib.loads((SRC.parent / "pyproject.toml").read_text(encoding="utf-8"))
    target = meta["project"]["scripts"]["evocad"]
    mod, _, attr = target.partition(":")
    assert mod.startswith("evocad.app."), target
    assert callable(getattr(importlib.import_module(mod), attr)), target
