"""Print and material perturbations of a layout: what one Monte-Carlo sample changes, and how.

Elements (:func:`elements`): every fold joint with a printed primitive (its stopper gap), every linear or
ring stretch primitive (its expanding layers), and three material properties (the rigid modulus, the
expanding modulus dry and swollen, the swelling volume change).

Models (units: mm, degrees; ``v`` is the printer's XY voxel):

* **stopper gap** ``g -> g + k v``: the joint's realized stop fold is recomputed through the profile's
  calibration (``FoldJoint(g + k v, D, ...).stop_fold``, which also gives the calibrated bending-line
  offset).  A gap printed at zero voxels fuses the stoppers: the joint cannot fold (it keeps its printed
  fold).  A gap so wide that the closed-form stop exceeds what a joint can fold stops at the bars'
  contact (``MAX_FOLD_DEG``).
* **expanding layer** ``t -> t + k v``: the material boundary moves, the printed length stays.  Linear
  stack: each of its ``n`` layers is ``k v`` thicker and its ``n + 1`` rigid disks together ``n k v``
  thinner; the extension scales with the layer, ``n (t_wet - t_dry) (t + k v) / t_dry``.  Ring: the
  expanding layer is ``k v`` thicker and the rigid one ``k v`` thinner (same wall); its bilayer's
  Timoshenko curvature ``k_T`` opens each half ring fully (half the circumference becomes the length,
  the profile's rule) when ``k_T R >= 1``, else only to the chord ``2 sin(pi R c / 2) / c`` of an arc of
  curvature ``c = 1/R - k_T``.  A layer printed at zero voxels leaves no bilayer: the ring does not open.
* **materials**: relative changes ``e`` (truncated normal) of the rigid modulus, of the expanding modulus
  (dry and swollen together) and of the swelling volume change ``J - 1`` (both the profile's
  ``swelling_volume_ratio`` and the linear layer's wet thickness ``t_dry + (t_wet - t_dry)(1 + e)``), as
  a perturbed copy of the profile (``dataclasses.replace``).

:func:`perturbed_layout` applies one :class:`Perturbation`; elements whose perturbation is zero are
left untouched, so a sample that draws nothing is the nominal layout exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from evocad.errors import ParameterError
from evocad.primitives import FoldJoint
from evocad.primitives.fold import MAX_FOLD_DEG

from .spec import ToleranceSpec

__all__ = ["Element", "Perturbation", "elements", "draw", "perturbed_layout", "perturbed_profile",
           "fold_sensitivity", "fold_sensitivity_detail", "MATERIAL_ELEMENTS"]

MATERIAL_ELEMENTS = ("rigid_modulus", "expanding_modulus", "swelling")


@dataclass(frozen=True)
class Element:
    """One perturbed quantity: ``kind`` is ``fold_gap``, ``linear_layer``, ``ring_layer`` or ``material``;
    ``unit`` ``voxel`` (integer offsets) or ``relative`` (a fraction)."""

    id: str
    kind: str
    unit: str


@dataclass(frozen=True)
class Perturbation:
    """One sample's draw: voxel offsets per fold joint and per stretch primitive (in :func:`elements`
    order) and relative material changes."""

    index: int
    gap_offsets: tuple[int, ...]
    layer_offsets: tuple[int, ...]
    rigid_modulus: float = 0.0
    expanding_modulus: float = 0.0
    swelling: float = 0.0

    def vector(self) -> np.ndarray:
        """All perturbations in :func:`elements` order (voxels, then relative fractions)."""
        return np.array([*self.gap_offsets, *self.layer_offsets, self.rigid_modulus, self.expanding_modulus,
                         self.swelling], float)


def _fold_joints(layout: Any) -> list[Any]:
    return [j for j in layout.joints if j.kind == "fold" and j.primitive is not None]


def _stretch_joints(layout: Any) -> list[Any]:
    return [j for j in layout.joints if j.kind == "stretch" and j.primitive is not None
            and j.primitive.get("kind") in ("linear", "ring")]


def elements(layout: Any) -> list[Element]:
    """The perturbed elements of ``layout``, in the order of :meth:`Perturbation.vector`."""
    out = [Element(j.id, "fold_gap", "voxel") for j in _fold_joints(layout)]
    out += [Element(j.id, f"{j.primitive['kind']}_layer", "voxel") for j in _stretch_joints(layout)]
    out += [Element(m, "material", "relative") for m in MATERIAL_ELEMENTS]
    return out


def draw(spec: ToleranceSpec, n_gaps: int, n_layers: int, seed: int, index: int) -> Perturbation:
    """Sample ``index`` of the run seeded ``seed``: its own stream (``SeedSequence(seed, spawn_key=(index,))``,
    the ``index``-th child of ``SeedSequence(seed).spawn``), so the draw depends on nothing else."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
    offsets = np.asarray(spec.voxel_offsets, int)

    def voxels(n: int, which: str) -> tuple[int, ...]:
        cum = spec.cumulative(which)
        k = np.minimum(np.searchsorted(cum, rng.random(n), side="right"), len(offsets) - 1)
        return tuple(int(o) for o in offsets[k])

    gaps = voxels(n_gaps, "gap")
    layers = voxels(n_layers, "layer")
    c = spec.truncate_sd
    lo = ndtr(-c)
    z = ndtri(lo + rng.random(3) * (1.0 - 2.0 * lo))  # standard normal truncated at +-c (inverse CDF)
    sd = (spec.modulus_relative_sd, spec.modulus_relative_sd, spec.swelling_relative_sd)
    rel = [float(s * zi) if s > 0 else 0.0 for s, zi in zip(sd, z)]
    return Perturbation(index, gaps, layers, *rel)


# --------------------------------------------------------------------------------------------------
# the perturbed profile and layout
# --------------------------------------------------------------------------------------------------


def perturbed_profile(profile: Any, p: Perturbation) -> Any:
    """``profile`` with the material changes of ``p`` (the same object when there are none)."""
    if p.rigid_modulus == 0.0 and p.expanding_modulus == 0.0 and p.swelling == 0.0:
        return profile
    mats = dict(profile.materials)
    rig, exp = mats["rigid"], mats["expanding"]
    fe, fs = 1.0 + p.expanding_modulus, 1.0 + p.swelling
    mats["rigid"] = replace(rig, youngs_modulus=rig.youngs_modulus * (1.0 + p.rigid_modulus))
    mats["expanding"] = replace(
        exp, youngs_modulus=exp.youngs_modulus * fe,
        youngs_modulus_swollen=None if exp.youngs_modulus_swollen is None else exp.youngs_modulus_swollen * fe,
        swelling_volume_ratio=None if exp.swelling_volume_ratio is None else 1.0 + (exp.swelling_volume_ratio - 1.0) * fs)
    lin = profile.linear
    linear = replace(lin, layer_wet=lin.layer_dry + (lin.layer_wet - lin.layer_dry) * fs)
    return replace(profile, materials=mats, linear=linear)


def realized_stop(profile: Any, gap: float, diameter: float, gaps: int, column: str, printed_fold: float,
                  lever: float = 0.0, lever_offset: float = 0.0) -> dict[str, Any]:
    """Stop fold (deg) and calibration of a joint printed with stopper ``gap`` (mm): fused at zero gap,
    at most ``MAX_FOLD_DEG``; otherwise ``FoldJoint(...).stop_fold`` (``lever``: its stopper levers)."""
    if gap <= 1e-9:
        return {"gap_mm": 0.0, "stop_fold_deg": printed_fold, "offset_mm": None, "calibrated": False, "state": "fused"}
    try:
        j = FoldJoint(gap, diameter, gaps=gaps, column=column, printed_fold=printed_fold, bar_length=0,
                      lever=lever, lever_offset=lever_offset, profile=profile)
        return {"gap_mm": j.gap, "stop_fold_deg": j.stop_fold, "offset_mm": j.offset, "calibrated": j.calibrated,
                "state": "ok"}
    except ParameterError:
        # the stoppers would let it fold past what a joint can (or below its printed fold): the closed form,
        # stopped at the bars' contact / the printed fold
        off = float(profile.fold_offset(gap, column))
        stop = math.degrees(gaps * gap / (max(diameter / 2, lever) - off))
        return {"gap_mm": gap, "stop_fold_deg": min(max(stop, printed_fold), MAX_FOLD_DEG), "offset_mm": off,
                "calibrated": bool(profile.is_calibrated_distance(gap)), "state": "limited"}


def _fold_joint(j: Any, k: int, profile: Any, voxel: float, cache: dict) -> Any:
    pr = j.primitive
    key = (round(max(pr["gap_mm"] + k * voxel, 0.0), 9), pr["stopper_diameter_mm"], pr.get("gaps", profile.fold.gaps),
           pr.get("column", "real"), j.fold_printed, pr.get("lever_mm", 0.0), pr.get("lever_offset_mm", 0.0))
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = realized_stop(profile, max(pr["gap_mm"] + k * voxel, 0.0), pr["stopper_diameter_mm"],
                                         key[2], key[3], j.fold_printed, key[5], key[6])
    f = profile.fold
    off = pr["offset_mm"] if hit["offset_mm"] is None else hit["offset_mm"]  # fused: any offset, it never bends
    prim = {**pr, "gap_mm": hit["gap_mm"], "offset_mm": off, "stop_fold_deg": hit["stop_fold_deg"],
            "stop_angle_deg": 180.0 - hit["stop_fold_deg"], "calibrated": hit["calibrated"],
            "length_mm": (key[2] + 1) * f.stopper_thickness + key[2] * hit["gap_mm"],
            "gap_offset_voxels": k, "tolerance_state": hit["state"]}
    return replace(j, primitive=prim, fold_realized=hit["stop_fold_deg"], calibrated=hit["calibrated"])


def ring_extension(radius: float, t_expanding: float, t_rigid: float, profile: Any) -> float:
    """Extension (mm) of a ring whose bilayer may be too weak to open it fully (see the module docs)."""
    if t_expanding <= 1e-9 or t_rigid <= 1e-9:
        return 0.0
    h = t_expanding + t_rigid
    k = float(profile.timoshenko_curvature(t_expanding, t_rigid))
    if k * radius >= 1.0:
        return (math.pi * radius + h) - (2 * radius + h)
    c = 1.0 / radius - k
    chord = 2.0 * math.sin(math.pi * radius * c / 2.0) / c
    return chord - 2.0 * radius


def _stretch_joint(j: Any, k: int, profile: Any, voxel: float) -> Any:
    pr = j.primitive
    d = k * voxel
    if pr["kind"] == "linear":
        n = int(pr["layers"])
        dry = profile.linear.layer_dry
        t = dry + d
        ext = n * (profile.linear.layer_wet - dry) * (t / dry)
        prim = {**pr, "layer_thickness_mm": t, "rigid_thickness_mm": pr["rigid_thickness_mm"] - n * d / (n + 1),
                "extension_mm": ext, "layer_offset_voxels": k}
    else:
        te, tr = pr["t_expanding_mm"] + d, pr["t_rigid_mm"] - d
        ext = ring_extension(pr["radius_mm"], te, tr, profile)
        prim = {**pr, "t_expanding_mm": max(te, 0.0), "t_rigid_mm": max(tr, 0.0), "extension_mm": ext,
                "layer_offset_voxels": k}
    return replace(j, primitive=prim, extension_realized=ext)


def perturbed_layout(layout: Any, p: Perturbation, cache: dict | None = None) -> Any:
    """A copy of ``layout`` printed and made with the errors of ``p`` (the layout itself is not changed)."""
    folds = _fold_joints(layout)
    stretches = _stretch_joints(layout)
    if len(p.gap_offsets) != len(folds) or len(p.layer_offsets) != len(stretches):
        raise ParameterError("perturbation", f"{len(p.gap_offsets)} gaps / {len(p.layer_offsets)} layers",
                             f"must match the layout's {len(folds)} fold joints / {len(stretches)} stretch primitives")
    nominal = layout.profile
    prof = perturbed_profile(nominal, p)
    voxel = nominal.printer.xy_resolution
    cache = {} if cache is None else cache
    new = {}
    for j, k in zip(folds, p.gap_offsets):
        if k != 0:
            new[j.id] = _fold_joint(j, k, nominal, voxel, cache)  # the stops are geometry: the nominal calibration
    materials_changed = prof is not nominal
    for j, k in zip(stretches, p.layer_offsets):
        if k != 0 or materials_changed:
            new[j.id] = _stretch_joint(j, k, prof, voxel)
    if not new and not materials_changed:
        return layout
    return replace(layout, profile=prof, joints=[new.get(j.id, j) for j in layout.joints])


# --------------------------------------------------------------------------------------------------
# fold sensitivity
# --------------------------------------------------------------------------------------------------


def fold_sensitivity_detail(layout: Any) -> dict[str, tuple[float, float]]:
    """Per printed fold joint: the change (deg) of its realized stop fold when its stopper gap is printed
    one voxel narrower and one voxel wider, ``(fold(g - v) - fold(g), fold(g + v) - fold(g))``, through the
    profile's calibration (a one-voxel gap printed at zero fuses: it loses its whole fold)."""
    prof = layout.profile
    voxel = prof.printer.xy_resolution
    out: dict[str, tuple[float, float]] = {}
    cache: dict = {}
    for j in _fold_joints(layout):
        nominal = _fold_joint(j, 0, prof, voxel, cache).fold_realized
        minus = _fold_joint(j, -1, prof, voxel, cache).fold_realized
        plus = _fold_joint(j, 1, prof, voxel, cache).fold_realized
        out[j.id] = (minus - nominal, plus - nominal)
    return out


def fold_sensitivity(layout: Any) -> dict[str, float]:
    """Each printed fold joint's sensitivity to one voxel of its stopper gap (deg/voxel): the larger
    change of its realized stop fold of the two directions (see :func:`fold_sensitivity_detail`)."""
    return {k: max(abs(a), abs(b)) for k, (a, b) in fold_sensitivity_detail(layout).items()}
