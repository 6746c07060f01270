"""Simulate the activation of a layout, write the pictures, print the metrics, plot the fold over time.

A layout JSON file (what ``evocad build`` writes as NAME.layout.json) holds everything the simulator
needs, so this script solves one, saves it, reads it back, and simulates that.  The simulator previews
the part *as quantized* (the printable joints, not the ideal ones), so its error against the target is
the honest one.  Pictures need the ``render`` extra (pyvista; ``make`` installs it); the plot of the fold
angle against the paper's Table 2 needs matplotlib (pyvista depends on it) and is skipped without it.

    python examples/simulate_and_plot.py [OUTDIR]          # default out/examples/simulate_and_plot

Units: millimetres, degrees, minutes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from evocad import Layout, load_design, render_final, render_gif, simulate, solve_layout

def hexagon_design(side: float = 20.0) -> dict:
    """The paper's hexagon (Fig. 2D) as a curve design: six bars printed in a line, five joints that fold
    by 60 deg each; the last side is 3/4 long so the free end clears the first bar
    (models/hexagon.toml is the same design as a file)."""
    lengths = [side] * 5 + [0.75 * side]
    target, x, y = [[0.0, 0.0]], 0.0, 0.0
    for k, length in enumerate(lengths):
        x += length * np.cos(np.radians(60 * k))
        y += length * np.sin(np.radians(60 * k))
        target.append([x, y])
    printed = [[float(s), 0.0] for s in np.cumsum([0.0] + lengths)]
    return {
        "name": "hexagon",
        "target": {"curve": target, "initial": printed},
        "alignment": {"resample": False, "scale": "match-length"},   # vertex k of the line -> vertex k
    }


def main(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    design = load_design(hexagon_design())
    lay_path = outdir / "hexagon.layout.json"
    lay_path.write_text(solve_layout(design).to_json())
    written.append(lay_path)

    # Simulate from the layout file alone (design= only adds the distance-to-surface metrics for surfaces).
    layout = Layout.from_json(lay_path.read_text())
    traj = simulate(layout, frames=40)
    m = traj.metrics
    f = m["final"]
    print(f"{m['name']}: {m['frames']} frames, {m['steps']} solved states, converged {m['converged']}, "
          f"fully activated after {m['time_to_full_activation_min']:.1f} min")
    print(f"  final shape   RMS {f['rms_mm']:.3f} mm ({f['rms_pct_diag']:.2f} % of the diagonal), max {f['max_mm']:.3f} mm")
    print(f"  joint angles  error max {f['joint_angle_error_max_deg']:.3f} deg (printable vs wanted angles)")
    print(f"  stops         {f['stops_engaged']} of {f['stops_total']} engaged, max rim force {f['contact_force_max_N']:.3g} N")
    print(f"  energy        " + ", ".join(f"{k} {v:.3g} N mm" for k, v in f["energy_by_kind"].items()))
    print(f"  solver        {m['solver']['iterations']} iterations in {m['solver']['seconds']:.2f} s, "
          f"{m['solver']['elements']} elastic elements on {m['solver']['bodies']} bodies")

    # Everything `evocad simulate` writes: trajectory arrays, metrics, final picture, activation film.
    npz = outdir / "hexagon.sim.npz"
    traj.save_npz(npz)
    written.append(npz)
    js = outdir / "hexagon.sim.json"
    js.write_text(json.dumps(m, indent=2) + "\n")
    written.append(js)
    written.append(render_final(traj, outdir / "hexagon.png"))
    written.append(render_gif(traj, outdir / "hexagon.gif", frames=20))

    # The fold of the first joint over time against the paper's Table 2 (times in min, fold in deg).
    fold = 180.0 - traj.joint_angles[:, 0]
    table = np.column_stack([layout.profile.kinetics.times, layout.profile.kinetics.folds])
    at_table = np.interp(table[:, 0], traj.times, fold)
    rms = float(np.sqrt(np.mean((at_table - table[:, 1]) ** 2)))
    print(f"  joint {traj.joint_ids[0]}: final fold {fold[-1]:.2f} deg; against Table 2 (first 7 min) "
          f"RMS {rms:.2f} deg, e.g. {at_table[-1]:.1f} vs {table[-1, 1]:.1f} deg at {table[-1, 0]:.2f} min")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("  matplotlib not installed: no plot")
    else:
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(traj.times, fold, "-", label=f"simulated joint {traj.joint_ids[0]}")
        ax.plot(table[:, 0], table[:, 1], "o", label="paper Table 2 (hexagon joint)")
        ax.set_xlabel("time in water (min)")
        ax.set_ylabel("fold (deg from straight)")
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        png = outdir / "hexagon_fold_over_time.png"
        fig.savefig(png, dpi=120)
        plt.close(fig)
        written.append(png)

    for p in written:
        print(f"wrote {p}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out/examples/simulate_and_plot"))
