"""``evocad simulate`` (and ``evocad build --simulate``): trajectory, summary, PNG and GIF, and the predicted
activated part (``NAME.final.stl``, world coordinates in mm) with its markers (``NAME.markers.csv``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .progress import Progress

__all__ = ["run_simulation", "run_simulation_for", "format_metrics"]


def format_metrics(m: dict[str, Any]) -> str:
    f = m["final"]
    lines = [
        f"{m['name']}: simulated {m['frames']} frames ({m['steps']} solved states, "
        f"{'converged' if m['converged'] else 'NOT CONVERGED'}) to {m['time_to_full_activation_min']:.1f} min",
        f"  final shape  RMS {f['rms_mm']:.3f} mm ({f['rms_pct_diag']:.2f} % of diagonal), "
        f"max {f['max_mm']:.3f} mm ({f['max_pct_diag']:.2f} %)",
        f"  joints       angle error max {f['joint_angle_error_max_deg']:.2f} deg, RMS {f['joint_angle_error_rms_deg']:.2f} deg",
    ]
    if "energy_by_kind" in f:
        energy = ", ".join(f"{k} {v:.3g}" for k, v in f["energy_by_kind"].items() if v)
        lines.append(f"  mechanics    {f['stops_engaged']}/{f['stops_total']} stops engaged "
                     f"(max rim force {f['contact_force_max_N']:.3g} N); elastic energy N mm: {energy or 'none'}")
    if "surface_distance_max_mm" in f:
        lines.append(f"  surface      max distance {f['surface_distance_max_mm']:.3f} mm")
    return "\n".join(lines)


def run_simulation_for(layout: Any, design: Any, outdir: "str | Path", *, frames: int | None = None, quiet: bool = False,
                       show: bool = False, build_report: "dict[str, Any] | None" = None,
                       assembly: Any = None) -> dict[str, Any]:
    """Simulate an already solved layout and write NAME.sim.npz / .sim.json / .png / .gif, the final
    state as NAME.final.glb / .final.stl / .markers.csv, and NAME.report.html (with ``build_report``, the
    build's report too) into ``outdir``.  ``assembly``: the layout's printable assembly if already built."""
    from ..assembly import build_assembly
    from ..design import Design, load_design
    from ..export import export_gltf, write_report_html
    from ..render import animate_in_viewer, render_final, render_gif
    from ..simulation import simulate
    from .lab.parts import write_final_stl, write_markers_csv
    from .outputs import staged_outputs

    if design is not None and not isinstance(design, Design):
        design = load_design(design)
    name = layout.name
    prog = Progress(f"evocad simulate {name}", 4, enabled=not quiet)
    opts = dict(design.simulation) if design is not None else {}
    if frames is not None:
        opts["frames"] = frames
    prog.stage("simulating activation")
    traj = simulate(layout, frames=opts.get("frames", 25), final_fraction=opts.get("final_fraction", 0.999),
                    design=design, progress=prog.update)
    protect = (design.source,) if design is not None and design.source else ()
    with staged_outputs(outdir, protect=protect) as out:
        prog.stage("writing trajectory")
        traj.save_npz(out.path(f"{name}.sim.npz"))
        out.path(f"{name}.sim.json").write_text(json.dumps(traj.metrics, indent=2, allow_nan=False) + "\n")
        write_final_stl(traj, out.path(f"{name}.final.stl"))
        write_markers_csv(traj, out.path(f"{name}.markers.csv"))
        prog.stage("rendering final state")
        render_final(traj, out.path(f"{name}.png"), design=design)
        prog.stage("rendering activation GIF")
        render_gif(traj, out.path(f"{name}.gif"))
        asm = assembly if assembly is not None else build_assembly(layout)
        glb = export_gltf(asm, out.path(f"{name}.final.glb"), trajectory=traj)
        reports = ([build_report] if build_report is not None else []) + [traj.metrics]
        write_report_html(out.path(f"{name}.report.html"), reports,
                          images=[out.path(f"{name}.png"), out.path(f"{name}.gif")], glb=glb)
    prog.done(f"wrote {len(out.committed)} files")
    print(format_metrics(traj.metrics))
    for p in out.committed:
        print(f"  {p}")
    if show:
        animate_in_viewer(traj)
    return traj.metrics


def run_simulation(design_path: Any, outdir: "str | Path", *, frames: int | None = None, quiet: bool = False,
                   show: bool = False) -> dict[str, Any]:
    """``evocad simulate DESIGN -o DIR``: solve the layout, then simulate it."""
    from ..design import Design, load_design
    from .pipeline import solve_layout

    design = design_path if isinstance(design_path, Design) else load_design(design_path)
    layout = solve_layout(design)
    return run_simulation_for(layout, design, outdir, frames=frames, quiet=quiet, show=show)
