"""The picture files: :func:`render_final` (PNG of the final state) and :func:`render_gif` (the activation
film), written atomically (temporary file beside the destination, then renamed)."""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from ..errors import EvocadError, ExportError
from ..export._atomic import atomic_output
from .drawing import _Drawing
from .frames import _GIF_FRAMES, final_metrics, sample_frames
from .scene import _pyvista, _Scene

__all__ = ["render_final", "render_gif"]

#: decades of the GIF's logarithmic colour scale, down from the film's largest distance to the target
GIF_DECADES = 3


@contextmanager
def _drawing(path: "str | os.PathLike[str]", scene: _Scene, size: tuple[int, int], hi: float, *, anti_alias: bool,
             titles: Sequence[str], lo: float = 0.0) -> Iterator[_Drawing]:
    """An off-screen drawing of ``scene`` (colour scale 0..``hi`` mm, or ``lo``..``hi`` logarithmic when
    ``lo > 0``; room for the longest of ``titles``), closed afterwards; a failure inside (other than an
    EvocadError) becomes an ExportError naming ``path``."""
    drawing = None
    try:
        drawing = _Drawing(scene, size, (lo, hi), anti_alias=anti_alias,
                           title_lines=max(t.count("\n") + 1 for t in titles),
                           title_chars=max(len(x) for t in titles for x in t.splitlines()), log=lo > 0.0)
        yield drawing
    except EvocadError:
        raise
    except Exception as exc:
        raise ExportError(f"cannot render {path}: {type(exc).__name__}: {exc}") from exc
    finally:
        if drawing is not None:
            drawing.close()


def _write_image(path: "str | os.PathLike[str]", image: np.ndarray, **options: Any) -> Path:
    """Write ``image`` atomically with imageio (``options`` go to ``imwrite``); returns the path."""
    _, iio = _pyvista()
    with atomic_output(path) as tmp:
        iio.imwrite(tmp, image, **options)
    return Path(path)


def render_final(traj: Any, path: "str | os.PathLike[str]", *, design: Any = None,
                 size: tuple[int, int] = (1200, 900)) -> Path:
    """Write a PNG of the final simulated state over the target, coloured by distance to the target.

    The structure (skeleton of bars, nodes and fold-joint disks from the last frame's poses) is mapped
    onto the target by ``traj.registration`` and coloured by each measured point's distance to its target
    point (colour bar "distance to target (mm)").  The target is a translucent surface for surface designs
    (``design.target.triangulate`` over the target points' extent plus a margin; without ``design``, the
    design stored in the layout, else a triangulation of the target points) and a thin grey polyline
    through the target points for curves.  The title names the design and gives the RMS / max error in
    mm and in % of the target's bounding-box diagonal (see :func:`final_metrics` for where they come
    from).  Grids are seen from an iso-like viewpoint, curves from above along the print normal.

    Returns the path written; raises :class:`~evocad.errors.ExportError` on failure (nothing written).
    """
    scene = _Scene(traj, design)
    m = final_metrics(traj)
    last = len(traj.times) - 1
    e = scene.errors(last)
    hi = max(float(e.max()) if len(e) else 0.0, 1e-3)
    t_min = float(np.asarray(traj.times, float)[last])
    frac = float(np.asarray(traj.fractions, float)[last])
    title = (f"{scene.name}: final state after {t_min:.1f} min in water ({100 * frac:.0f} % activated)\n"
             f"RMS {m['rms_mm']:.2f} mm ({m['rms_pct_diag']:.2f} % of bbox diagonal),  "
             f"max {m['max_mm']:.2f} mm ({m['max_pct_diag']:.2f} %)")
    with _drawing(path, scene, size, hi, anti_alias=True, titles=[title]) as drawing:
        drawing.update(last, title)
        drawing.frame_camera(scene.structure_points([last]))
        img = drawing.image()
    return _write_image(path, img, extension=".png")


def render_gif(traj: Any, path: "str | os.PathLike[str]", *, frames: "int | Sequence[int] | None" = None,
               size: tuple[int, int] = (800, 600), fps: float = 8, design: Any = None,
               hold: float = 1.5) -> Path:
    """Write an animated GIF of the activation, from the printed (flat) part to the final state.

    ``frames``: how many frames (default 30, spread evenly in activation, see :func:`sample_frames`) or
    the trajectory frame indices to show.  Every frame is rendered off-screen with one fixed camera that
    frames the whole motion and the target (drawn as in :func:`render_final`); the structure is fitted
    onto the target frame by frame (see :func:`frame_registrations`; the last frame uses
    ``traj.registration``), coloured by its distance to the target on one logarithmic colour scale for the
    whole film (:data:`GIF_DECADES` decades down from its largest distance; smaller ones take the bottom
    colour), and titled with the time in water (min) and the activation (%).  The last frame (the final state) is
    held ``hold`` seconds; the GIF loops.  Returns the path written; raises
    :class:`~evocad.errors.ExportError` on failure (nothing written).
    """
    if isinstance(fps, bool) or not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 100):
        raise ExportError(f"fps={fps!r} is invalid: must be > 0 and <= 100")
    scene = _Scene(traj, design)
    idx = sample_frames(traj, _GIF_FRAMES if frames is None else frames)
    scene.follow(idx)
    hi = max(max(float(scene.errors(f).max()) if len(scene.target) else 0.0 for f in idx), 1e-3)
    # one logarithmic scale for the film, three decades down from its largest distance: the printed part's
    # millimetres and the final state's tenths or hundredths both stay readable (a linear scale set by the
    # flat first frame left the final frames one colour)
    lo = hi / 10 ** GIF_DECADES
    times = np.asarray(traj.times, float)
    fracs = np.asarray(traj.fractions, float)
    images: list[np.ndarray] = []
    titles = [f"{scene.name}   t = {times[f]:.1f} min   activation {100 * fracs[f]:.0f} %" for f in idx]
    with _drawing(path, scene, size, hi, anti_alias=False, titles=titles, lo=lo) as drawing:
        drawing.frame_camera(scene.structure_points(idx))
        for f, title in zip(idx, titles):
            drawing.update(f, title)
            images.append(drawing.image())
    step = int(round(1000.0 / fps))
    durations = [step] * len(images)
    durations[-1] = max(step, int(round(1000.0 * max(float(hold), 0.0))))
    indexed, palette = _palettize(images)
    return _write_image(path, indexed, extension=".gif", mode="P", palette=palette, duration=durations, loop=0)


def _palettize(images: Sequence[np.ndarray]) -> tuple[np.ndarray, bytes]:
    """One 256-colour palette for the whole film (from a few of its frames) and every frame mapped onto
    it: consistent colours from frame to frame, and much faster than quantizing each frame."""
    from PIL import Image

    pick = sorted({int(i) for i in np.linspace(0, len(images) - 1, min(5, len(images))).round()})
    sample = Image.fromarray(np.concatenate([images[i] for i in pick], axis=0))
    pal = sample.quantize(256, method=Image.Quantize.FASTOCTREE)
    out = np.stack([np.asarray(Image.fromarray(im).quantize(palette=pal, dither=Image.Dither.NONE)) for im in images])
    colours = (pal.getpalette() or [])[: 3 * 256]
    colours += [0] * (3 * 256 - len(colours))
    return out.astype(np.uint8), bytes(colours)
