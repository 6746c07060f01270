"""The corpus of bad inputs: design files, meshes, profiles and command lines that evocad must refuse in
one line (exit 2) without writing anything.  Each case names the words of which the error must hold one
(the key, the file or the option)."""

from __future__ import annotations

from pathlib import Path

import _meshes as M
from _fuzz import Case

GOOD_SURFACE = """name = "fz"
[target]
surface = "2*sin(2*pi*x/40)"
[grid]
size = [20.0, 20.0]
cells = [2, 2]
"""

CURVE = """name = "fzc"
[target]
curve = {curve}
initial = [[0, 0], [30, 0]]
"""


def surface(target: str = 'surface = "2*sin(2*pi*x/40)"', grid: str = "size = [20.0, 20.0]\ncells = [2, 2]",
            extra: str = "", name: str = '"fz"') -> str:
    return f"name = {name}\n{extra}\n[target]\n{target}\n[grid]\n{grid}\n"


def mesh_design(mesh: str) -> str:
    return surface(target=f'mesh = "{mesh}"', grid="size = [20.0, 20.0]\ncells = [2, 2]")


def _mesh(make, writer=M.write_obj):
    return lambda p: writer(p, *make())


BUILD = ("build", "d.toml", "-o", "{out}")

DESIGNS: list[Case] = [
    # the file itself
    Case("not-toml", BUILD, ("d.toml", "TOML"), {"d.toml": "name = = 3\n[[["}),
    Case("binary-garbage", BUILD, ("d.toml",), {"d.toml": bytes(range(256)) * 4}),
    Case("empty-file", BUILD, ("name",), {"d.toml": ""}),
    Case("missing-file", ("build", "missing.toml", "-o", "{out}"), ("missing.toml",)),
    Case("design-is-folder", ("build", "sub", "-o", "{out}"), ("sub",), {"sub/x": "x"}),
    # keys
    Case("unknown-top-key", BUILD, ("colour",), {"d.toml": surface(extra='colour = "red"')}),
    Case("unknown-grid-key", BUILD, ("grid.cels",), {"d.toml": surface(grid="size = [20.0, 20.0]\ncels = [2, 2]")}),
    Case("name-missing", BUILD, ("name",), {"d.toml": surface().replace('name = "fz"', "")}),
    Case("name-trailing-newline", BUILD, ("name",), {"d.toml": surface(name='"small\\n"')}),
    Case("name-path", BUILD, ("name",), {"d.toml": surface(name='"../evil"')}),
    Case("name-too-long", BUILD, ("name",), {"d.toml": surface(name='"' + "a" * 65 + '"')}),
    Case("name-space", BUILD, ("name",), {"d.toml": surface(name='"a b"')}),
    Case("name-number", BUILD, ("name",), {"d.toml": surface(name="3")}),
    Case("name-unicode", BUILD, ("name",), {"d.toml": surface(name='"caf\u00e9"')}),
    # surface expressions
    Case("expr-1000-digits", BUILD, ("target.surface",), {"d.toml": surface(target=f'surface = "{"9" * 1000}*x"')}),
    Case("expr-1e300", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "1e300*x"')}),
    Case("expr-1e999", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "1e999*x"')}),
    Case("expr-hex-huge", BUILD, ("target.surface",), {"d.toml": surface(target=f'surface = "0x{"f" * 300}*x"')}),
    Case("expr-power-tower", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "9**9**9**9*x"')}),
    Case("expr-import", BUILD, ("target.surface",),
         {"d.toml": surface(target="surface = \"__import__('os').system('touch pwned')\"")}),
    Case("expr-attribute", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "x.real"')}),
    Case("expr-lambda", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "(lambda: 1)()"')}),
    Case("expr-too-long", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "' + "x+" * 1500 + 'x"')}),
    Case("expr-log-negative", BUILD, ("target.surface",), {"d.toml": surface(target='surface = "log(x)"')}),
    Case("expr-sliver", ("build", "d.toml", "-o", "{out}", "--quiet"), ("target", "covers only"),
         {"d.toml": surface(target='surface = "1000*sin(x)"', grid="size = [80.0, 80.0]\ncells = [2, 2]")}),
    Case("two-targets", BUILD, ("target",), {"d.toml": surface(target='surface = "x"\nmesh = "m.obj"')}),
    # grid
    Case("grid-negative", BUILD, ("grid.size",), {"d.toml": surface(grid="size = [20.0, -1.0]\ncells = [2, 2]")}),
    Case("grid-nan", BUILD, ("grid.size",), {"d.toml": surface(grid="size = [nan, 20.0]\ncells = [2, 2]")}),
    Case("grid-inf", BUILD, ("grid.size",), {"d.toml": surface(grid="size = [inf, 20.0]\ncells = [2, 2]")}),
    Case("grid-cells-zero", BUILD, ("grid.cells",), {"d.toml": surface(grid="size = [20.0, 20.0]\ncells = [0, 2]")}),
    Case("grid-cells-huge", BUILD, ("grid.cells",), {"d.toml": surface(grid="size = [20.0, 20.0]\ncells = [100000, 2]")}),
    Case("grid-cells-float", BUILD, ("grid.cells",), {"d.toml": surface(grid="size = [20.0, 20.0]\ncells = [2.5, 2]")}),
    Case("grid-size-string", BUILD, ("grid.size",), {"d.toml": surface(grid='size = "big"\ncells = [2, 2]')}),
    Case("grid-int-1000-digits", BUILD, ("grid.size",), {"d.toml": surface(grid=f"size = [{'9' * 1000}, 20.0]\ncells = [2, 2]")}),
    # options
    Case("method-unknown", BUILD, ("alignment.method",), {"d.toml": surface() + '[alignment]\nmethod = "magic"\n'}),
    Case("strict-string", BUILD, ("layout.strict",), {"d.toml": surface() + '[layout]\nstrict = "yes"\n'}),
    Case("node-arm-nan", BUILD, ("layout.node_arm",), {"d.toml": surface() + "[layout]\nnode_arm = nan\n"}),
    Case("sim-frames-one", BUILD, ("simulation.frames",), {"d.toml": surface() + "[simulation]\nframes = 1\n"}),
    Case("sim-frames-huge", BUILD, ("simulation.frames",), {"d.toml": surface() + "[simulation]\nframes = 100000000\n"}),
    # profile references
    Case("profile-unknown", BUILD, ("profile",), {"d.toml": surface(extra='profile = "nope"')}),
    Case("profile-not-toml", BUILD, ("profile",), {"d.toml": surface(extra='profile = "/etc/hostname"')}),
    Case("profile-not-toml-relative", BUILD, ("profile",),
         {"d.toml": surface(extra='profile = "secret.txt"'), "secret.txt": "password = 'hunter2'\n"}),
    # curves
    Case("curve-1e300", BUILD, ("target.curve",), {"d.toml": CURVE.format(curve="[[0, 0], [1e300, 0], [20, 5]]")}),
    Case("curve-1000-digits", BUILD, ("target.curve",), {"d.toml": CURVE.format(curve=f"[[0, 0], [{'9' * 1000}, 0]]")}),
    Case("curve-one-point", BUILD, ("target.curve",), {"d.toml": CURVE.format(curve="[[0, 0]]")}),
    Case("curve-coincident", BUILD, ("target.curve",), {"d.toml": CURVE.format(curve="[[0, 0], [0, 0], [5, 5]]")}),
    Case("curve-nan", BUILD, ("target.curve",), {"d.toml": CURVE.format(curve="[[0, 0], [nan, 0]]")}),
    Case("curve-with-grid", BUILD, ("grid",),
         {"d.toml": CURVE.format(curve="[[0, 0], [10, 5], [20, 0]]") + "[grid]\nsize = [1.0, 1.0]\ncells = [1, 1]\n"}),
]

MESHES: list[Case] = [
    Case("mesh-missing", BUILD, ("target.mesh", "nope.obj"), {"d.toml": mesh_design("nope.obj")}),
    Case("mesh-nan", BUILD, ("target.mesh", "m.obj"), {"d.toml": mesh_design("m.obj"), "m.obj": _mesh(M.nan_patch)}),
    Case("mesh-inf", BUILD, ("target.mesh", "m.obj"),
         {"d.toml": mesh_design("m.obj"), "m.obj": _mesh(lambda: M.nan_patch(float("inf")))}),
    Case("mesh-huge-coordinate", BUILD, ("target.mesh", "m.obj"),
         {"d.toml": mesh_design("m.obj"), "m.obj": _mesh(lambda: M.nan_patch(1e300))}),
    Case("mesh-stacked-sheets", BUILD, ("target.mesh", "m.stl"),
         {"d.toml": mesh_design("m.stl"), "m.stl": _mesh(M.stacked_sheets, M.write_binary_stl)}),
    Case("mesh-fin", BUILD, ("target.mesh", "m.obj"), {"d.toml": mesh_design("m.obj"), "m.obj": _mesh(M.fin_patch)}),
    Case("mesh-980k-faces", BUILD, ("target.mesh", "big.stl"),
         {"d.toml": mesh_design("big.stl"), "big.stl": lambda p: M.huge_stl_header(p, 980_000)}),
    Case("mesh-wrong-suffix", BUILD, ("target.mesh", "m.txt"), {"d.toml": mesh_design("m.txt"), "m.txt": "v 0 0 0\n"}),
    Case("mesh-garbage-stl", BUILD, ("target.mesh", "m.stl"), {"d.toml": mesh_design("m.stl"), "m.stl": b"\x00\xff" * 100}),
    Case("mesh-empty-obj", BUILD, ("target.mesh", "m.obj"), {"d.toml": mesh_design("m.obj"), "m.obj": ""}),
    Case("mesh-closed-box", BUILD, ("target.mesh", "m.obj"),
         {"d.toml": mesh_design("m.obj"), "m.obj": lambda p: __import__("trimesh").creation.box((10, 10, 10)).export(str(p))}),
]

COMMANDS: list[Case] = [
    Case("no-command", (), ("command", "usage")),
    Case("unknown-command", ("frobnicate",), ("frobnicate",)),
    Case("build-no-output", ("build", "d.toml"), ("-o", "output"), {"d.toml": GOOD_SURFACE}),
    Case("output-empty", ("build", "d.toml", "-o", ""), ("output", "-o"), {"d.toml": GOOD_SURFACE}),
    Case("output-proc", ("build", "d.toml", "-o", "/proc/evocad-fuzz"), ("/proc/evocad-fuzz",), {"d.toml": GOOD_SURFACE}),
    Case("output-is-file", ("build", "d.toml", "-o", "f.txt"), ("f.txt",), {"d.toml": GOOD_SURFACE, "f.txt": "keep\n"}),
    Case("output-under-file", ("build", "d.toml", "-o", "f.txt/sub"), ("f.txt",), {"d.toml": GOOD_SURFACE, "f.txt": "keep\n"}),
    Case("frames-zero", ("build", "d.toml", "-o", "{out}", "--simulate", "--frames", "0"), ("--frames",), {"d.toml": GOOD_SURFACE}),
    Case("frames-one", ("build", "d.toml", "-o", "{out}", "--simulate", "--frames", "1"), ("--frames",), {"d.toml": GOOD_SURFACE}),
    Case("frames-huge", ("build", "d.toml", "-o", "{out}", "--simulate", "--frames", "100000000"), ("--frames",),
         {"d.toml": GOOD_SURFACE}),
    Case("frames-not-int", ("simulate", "d.toml", "-o", "{out}", "--frames", "many"), ("--frames",), {"d.toml": GOOD_SURFACE}),
    Case("simulate-frames-one", ("simulate", "d.toml", "-o", "{out}", "--frames", "1"), ("--frames",), {"d.toml": GOOD_SURFACE}),
    Case("linear-nan", ("primitive", "linear", "--extension", "nan", "-o", "{out}"), ("extension",)),
    Case("linear-negative", ("primitive", "linear", "--extension", "-1", "-o", "{out}"), ("extension",)),
    Case("fold-nan", ("primitive", "fold", "--angle", "nan", "-o", "{out}"), ("angle",)),
    Case("primitive-name-newline", ("primitive", "linear", "--extension", "2", "--name", "a\nb", "-o", "{out}"), ("--name",)),
    Case("primitive-name-path", ("primitive", "linear", "--extension", "2", "--name", "../x", "-o", "{out}"), ("--name",)),
    Case("coupon-negative-side", ("coupon", "hexagon", "--side", "-1", "-o", "{out}"), ("side",)),
    Case("profile-show-missing", ("profile", "show", "missing.toml"), ("missing.toml",)),
]

ALL: list[Case] = DESIGNS + MESHES + COMMANDS
