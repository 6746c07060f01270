"""Draw the printed "MIT" and the activated "SAL" of the paper's Fig. 4C and write models/mit_sal.toml.

The curve is one chain of bars with a fold joint at every interior vertex (``evocad.layout.curve``).  A
joint is printed bent to MIT's turn there and can only fold *further toward its stoppers*: at vertex k,
with MIT turning ``t0`` and SAL turning ``t1`` (degrees, + = left), the joint is printable iff

* ``t0 == 0`` (printed straight: it may fold either way), or
* SAL turns the same way, more strongly (``|t1| > |t0|``), or
* SAL turns the other way, much more strongly (a back-bent print: ``|t0| < ~0.7 |t1|``).

So MIT may only have a corner where SAL has a stronger one.  Both words are written here as *turtle*
programs over the same bars (``resample = false`` in the design file: vertex k of MIT is vertex k of SAL)
and the letter forms are chosen so that every MIT corner lands on a SAL corner:

=====================================  =======================================================
MIT (printed, flat)                    SAL (activated)
=====================================  =======================================================
M drawn from its right foot: right     S from its top-right beak: top line (free), the upper
leg, rounded right shoulder (3 left    bowl (3 stronger left turns host the shoulder), the
turns)                                 middle line
inner leg down, the V (one sharp       the lower bowl, pointed at the vertex that hosts the V
right turn), inner leg up
rounded left shoulder (3 left turns)   a small curl under the S (the swash) hosts it
left leg down, turn east (underline)   the underline under the S, the A's left foot hosts the
                                       turn
underline under the M (straight)       A's left leg, apex, right leg down to the crossbar (free)
I's foot (turn north)                  the A's crossbar loop (its first left turn hosts it)
I up (straight)                        rest of the crossbar loop, A's right leg, a small dip
I's top (turn east: ligature into T)   the L's upstroke turn (turning the other way, 135 deg)
T's crossbar (straight)                the L's upstroke
T's crossbar end loop (2 right turns)  the L's top loop (2 right turns)
T's return line, T's stem junction     the L's stem; its one-bar step hosts the stem junction
T's stem down (straight)               rest of the L's stem, its corner and foot (free)
=====================================  =======================================================

Joints that fold a lot lengthen the chain (their virtual vertex moves out along the bars), so a chord of
SAL is not the chord of MIT: :func:`compensate` asks the evocad layout solver how much every bar would
have to stretch and corrects SAL's bar lengths by exactly that, so the part only folds (no stretching
primitive, no shrink).  The design file holds the resulting points as plain data.

Usage::

    python examples/draw_mit_sal.py                     # writes models/mit_sal.toml
    python examples/draw_mit_sal.py --plot mit_sal.png  # also plots printed / target / predicted
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "src") not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT / "src"))


@dataclass
class Params:
    """Letter proportions, in bars (5 mm each unless noted) and degrees."""

    bar: float = 5.0  # mm
    swash_bar: float = 4.0  # mm, bars of the M's left shoulder / the S's swash curl
    leg: int = 7  # M's outer legs (the S's top line)
    inner: int = 7  # M's inner legs (the S's middle and bottom)
    shoulder: float = 48.0  # each of the 3 turns of an M shoulder
    shoulder_gap: int = 1  # bars between the turns of the M's right shoulder (the S's upper bowl)
    swash_gap: int = 1  # bars between the turns of the M's left shoulder (the S's swash)
    a_leg: int = 9  # A's legs
    a_upper: int = 4  # A: apex to crossbar, along the right leg
    a_cross: int = 2  # A's crossbar
    a_lower: int = 4  # A: crossbar to the foot
    a_lean: float = 22.0  # A's legs from vertical
    dip: int = 2  # A -> L connector (dips 45 deg)
    t_cross: int = 8  # T's crossbar = L's upstroke
    t_loop: int = 2  # T's crossbar thickness = L's top loop width
    t_right: int = 4  # T: crossbar end to stem = L: top to the step
    l_foot: int = 3  # L's foot
    margin: float = 4.0  # deg: SAL folds at least this much further than MIT is printed


@dataclass
class Chain:
    turns: np.ndarray  # per interior vertex, deg
    bars: np.ndarray  # per bar, mm
    marks: dict[str, int] = field(default_factory=dict)  # feature -> vertex


def arch(n: int, a: float, gap: int = 1) -> list:
    """``n`` turns of ``a`` deg, ``gap`` bars apart."""
    out: list = []
    for i in range(n):
        out += [("t", a)] + ([gap] if i < n - 1 else [])
    return out


def expand(tokens: list) -> np.ndarray:
    """Turtle tokens (int: that many straight bars, ("t", deg): a turn at the current vertex) -> turns."""
    turns: list[float] = []
    pending = None
    nbars = 0
    for x in tokens:
        if isinstance(x, tuple):
            assert pending is None, f"two turns at vertex {nbars}"
            pending = x[1]
            continue
        for _ in range(int(x)):
            if nbars:
                turns.append(pending or 0.0)
            pending = None
            nbars += 1
    assert pending is None
    return np.array(turns, float)


def points(turns: np.ndarray, bars: np.ndarray, heading: float, start=(0.0, 0.0)) -> np.ndarray:
    h = np.radians(heading + np.concatenate([[0.0], np.cumsum(turns)]))
    step = np.stack([np.cos(h), np.sin(h)], 1) * np.asarray(bars, float)[:, None]
    return np.vstack([start, np.asarray(start) + np.cumsum(step, axis=0)])


def mit(p: Params) -> Chain:
    """MIT: M (from its right foot, rounded shoulders), underline, I, T (ligature from the I's top)."""
    sh = p.shoulder
    v_turn = -(6 * sh - 180)  # the V between the shoulders
    under = p.a_leg + p.a_upper + p.a_cross  # the underline: I's foot lands on the A's crossbar loop
    i_height = 1 + p.a_cross + p.a_lower + p.dip  # the I's top lands on the L's upstroke turn
    sg = p.shoulder_gap
    head = [p.leg, *arch(3, sh, sg), p.inner, ("t", v_turn), p.inner, *arch(3, sh, p.swash_gap), p.leg + 1,
            ("t", 90.0), under, ("t", 90.0), i_height, ("t", -90.0), p.t_cross, ("t", -90.0), p.t_loop,
            ("t", -90.0), p.t_right, ("t", 90.0)]
    m: dict[str, int] = {}
    m["shoulder2"] = p.leg
    m["V"] = p.leg + 2 * sg + p.inner
    m["shoulder1"] = m["V"] + p.inner
    m["underline"] = m["shoulder1"] + 2 * p.swash_gap + p.leg + 1
    m["I_foot"] = m["underline"] + under
    m["I_top"] = m["I_foot"] + i_height
    m["T_end"] = m["I_top"] + p.t_cross
    m["T_stem"] = m["T_end"] + p.t_loop + p.t_right
    # the T's stem runs to the chain's end, as long as the L's remaining stem and foot
    n = m["T_end"] + p.t_loop + p.t_cross + p.l_foot
    stem = n - m["T_stem"]
    turns = expand(head + [stem])
    assert len(turns) == n - 1
    bars = np.full(n, p.bar)
    bars[m["shoulder1"] - 1:m["shoulder1"] + 2 * p.swash_gap + 1] = p.swash_bar
    return Chain(turns, bars, m)


def sal(p: Params, m: dict[str, int], n: int) -> np.ndarray:
    """SAL's turns, placed on the vertices where MIT has its corners (keys of ``m``)."""
    t = np.zeros(n - 1)
    mg = p.margin

    def put(v: int, a: float) -> None:
        t[v - 1] += a

    sh = p.shoulder
    # S: a one-bar beak, then the top line going west
    put(1, 90.0)
    # upper bowl: the shoulder's three turns, stronger, plus gentle free turns around them
    up = sh + mg
    rest = (180.0 - 3 * up) / 4
    sg = p.shoulder_gap
    for dv in (-2, -1, 2 * sg + 1, 2 * sg + 2):
        put(m["shoulder2"] + dv, rest)
    for i in range(3):
        put(m["shoulder2"] + i * sg, up)
    # lower bowl: pointed at the V, curved arms
    v_turn = -(6 * sh - 180)
    arms = {-3: -10.0, -2: -12.0, -1: -10.0, 0: v_turn - mg - 4, 1: -10.0, 2: -12.0}
    arms[3] = -180.0 - sum(arms.values())
    for dv, a in arms.items():
        put(m["V"] + dv, a)
    # swash: a small curl under the S that hosts the left shoulder
    sw = sh + mg
    wg = p.swash_gap
    for i in range(3):
        put(m["shoulder1"] + i * wg, sw)
    put(m["shoulder1"] - 1, (180 - 3 * sw) / 2)
    put(m["shoulder1"] + 2 * wg + 1, (180 - 3 * sw) / 2)
    # underline east, a small dip, the A's left foot (hosts MIT's turn into its underline)
    g = p.a_lean
    foot = 90.0 + mg + 1
    put(m["underline"] - 1, -(foot - (90 - g)))
    put(m["underline"], foot)
    apex = m["underline"] + p.a_leg
    put(apex, -(180 - 2 * g))
    cross = apex + p.a_upper
    put(cross, -(90 + g))
    loop1 = cross + p.a_cross
    assert loop1 == m["I_foot"]
    put(loop1, 90.0 + mg + 1)  # hosts the I's foot
    put(loop1 + 1, 90.0 - mg - 1)
    put(loop1 + 1 + p.a_cross, -(90 - g))
    foot2 = loop1 + 1 + p.a_cross + p.a_lower
    put(foot2, (90 - g) - 45.0)  # into the dip
    up_l = foot2 + p.dip
    assert up_l == m["I_top"]
    put(up_l, 135.0)  # the L's upstroke turn; hosts the I's top (a back-bent print)
    top1 = up_l + p.t_cross
    assert top1 == m["T_end"]
    lt = 92.0
    put(top1, -lt)
    put(top1 + p.t_loop, -lt)  # the L's top loop hosts the T's crossbar end
    step = top1 + p.t_loop + p.t_right
    assert step == m["T_stem"]
    put(step, 2 * lt - 180 + 90 + mg + 1)  # the step in the L's stem hosts the T's stem junction
    put(step + 1, -(90 + mg + 1))
    corner = top1 + p.t_loop + p.t_cross
    put(corner, 90.0)
    return t


def feasible(t0: np.ndarray, t1: np.ndarray, back: float = 0.72) -> list[int]:
    """Vertices where a joint printed at t0 cannot reach t1 (the rule of evocad.layout.curve._feasible)."""
    bad = []
    for k, (a, b) in enumerate(zip(t0, t1)):
        if a == 0.0:
            continue
        d = 1.0 if b >= 0 else -1.0
        u0, u1 = d * a, abs(b)
        if not (u0 < u1 and u0 > -back * u1):
            bad.append(k + 1)
    return bad


def compensate(P0: np.ndarray, t1: np.ndarray, bars: np.ndarray, heading: float, iters: int = 3):
    """SAL bar lengths at which no bar has to stretch or shrink (the joints' own elongation included)."""
    from evocad.design import load_design
    from evocad import solve_layout

    L1 = np.array(bars, float)
    for _ in range(iters):
        P1 = points(t1, L1, heading)
        d = load_design({"name": "mit_sal", "target": {"curve": P1.tolist(), "initial": P0.tolist()},
                         "alignment": {"resample": False, "scale": "as-given"}})
        need = np.array([b["extension_required_mm"] for b in solve_layout(d).meta["bars"]])
        L1 = L1 - need
        if np.abs(need).max() < 1e-9:
            break
    return points(t1, L1, heading), L1


def design(p: Params | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(printed MIT points, target SAL points), (n + 1, 2) mm each."""
    p = p or Params()
    c = mit(p)
    t1 = sal(p, c.marks, len(c.bars))
    bad = feasible(c.turns, t1)
    if bad:
        raise SystemExit(f"infeasible vertices: {bad}")
    P0 = points(c.turns, c.bars, 90.0)
    P1, _ = compensate(P0, t1, c.bars, 90.0)  # the beak goes up, then the top line west
    return P0, P1


def _num(x: float) -> str:
    x = float(x)
    return "0.0" if abs(x) < 1e-12 else repr(x)


def _fmt(P: np.ndarray) -> str:
    # full precision: the solver treats a vertex as printed straight only if MIT turns < 1e-9 deg there
    return "\n".join(f"  [{_num(x)}, {_num(y)}]," for x, y in P)


def write_toml(path: Path, P0: np.ndarray, P1: np.ndarray) -> None:
    text = f'''# The paper's Fig. 4C: a curve printed flat as connected capital letters "MIT" that folds in the print
# plane into a formation similar to "SAL".  Generated by examples/draw_mit_sal.py (it explains how the
# letter forms were chosen so that every joint is printable); regenerate with
#     python examples/draw_mit_sal.py
# Vertex k of `initial` (MIT, printed) becomes vertex k of `curve` (SAL, activated); {len(P0) - 1} bars,
# 5 mm (4 mm in the M's left shoulder), SAL's bars corrected for the joints' own elongation so the part
# only folds.
name = "mit_sal"
description = "Fig. 4C: MIT printed flat folds in the print plane into SAL ({len(P0) - 1} bars, folding only)"

[target]
curve = [
{_fmt(P1)}
]
initial = [
{_fmt(P0)}
]

[alignment]
resample = false          # the correspondence is designed: vertex k of MIT is vertex k of SAL
scale = "match-length"    # no-op here (the bar lengths already match); guards against any shrink
'''
    path.write_text(text)


def plot(P0: np.ndarray, P1: np.ndarray, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evocad.design import load_design
    from evocad import solve_layout
    from evocad.metrics import rigid_register

    d = load_design({"name": "mit_sal", "target": {"curve": P1.tolist(), "initial": P0.tolist()},
                     "alignment": {"resample": False, "scale": "match-length"}})
    lay = solve_layout(d)
    T = np.asarray(lay.target_points)
    Q = np.asarray(lay.predicted["points_mm"])
    r, t = rigid_register(Q, T)
    Q = Q @ r.T + t
    fig, ax = plt.subplots(1, 2, figsize=(16, 5.5))
    ax[0].plot(P0[:, 0], P0[:, 1], "k-", lw=2.5)
    ax[0].plot(P0[:, 0], P0[:, 1], "r.", ms=4)
    ax[0].set_title("printed: MIT")
    ax[1].plot(T[:, 0], T[:, 1], "-", color="tab:blue", lw=6, alpha=0.35, label="target: SAL")
    ax[1].plot(Q[:, 0], Q[:, 1], "k-", lw=1.2, label="predicted (quantized layout)")
    ax[1].plot(Q[:, 0], Q[:, 1], "r.", ms=3)
    inf = [i for i in lay.issues if i.severity == "infeasible"]
    ax[1].set_title(f"activated: SAL  (max error {lay.predicted['max_pct_diag']:.2f} % of diagonal, "
                    f"{len(inf)} infeasible)")
    ax[1].legend(loc="upper right", fontsize=8)
    for a in ax:
        a.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(png, dpi=90)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "models" / "mit_sal.toml")
    ap.add_argument("--plot", type=Path, default=None, help="also write a PNG: printed, target, predicted")
    a = ap.parse_args(argv)
    P0, P1 = design()
    write_toml(a.out, P0, P1)
    print(f"wrote {a.out} ({len(P0) - 1} bars)")
    if a.plot:
        plot(P0, P1, a.plot)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
