"""Which elements dominate the spread of a tolerance run.

Screening: for every element that varied, the least-squares slope of the per-sample RMS error on its
perturbation and their correlation ``r``, ranked by ``r^2`` (its share of the error variance).  With
``N`` samples and ``m`` elements, chance alone gives ``|r|`` up to about ``tanh(z / sqrt(N - 3))``,
``z`` the two-sided 5 % normal quantile after a Bonferroni correction for ``m`` elements (Fisher's
z-transform); entries above that floor are flagged.

Check: each of the top candidates is then simulated once more with only that element perturbed (+1
voxel; materials +1 standard deviation), and the change of the RMS error from the nominal one is reported
per unit (mm per voxel, or mm per unit relative change): a measured effect, not a regression estimate.
The candidates are finally ordered by that effect times the element's spread (its contribution, mm).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy.special import ndtri

from .perturb import Element, Perturbation
from .spec import ToleranceSpec

__all__ = ["screen", "noise_floor", "check_perturbations", "attach_checks", "varying_elements"]


def noise_floor(samples: int, elements: int) -> float:
    """Largest ``|r|`` chance gives among ``elements`` independent correlations of ``samples`` points
    (family-wise 5 %, Bonferroni, Fisher z); 1.0 when there are too few samples to tell anything."""
    if samples <= 3 or elements < 1:
        return 1.0
    z = float(ndtri(1.0 - 0.025 / elements))
    return math.tanh(z / math.sqrt(samples - 3))


def varying_elements(draws: Sequence[Perturbation]) -> np.ndarray:
    """Mask of the elements whose perturbation differs between the samples."""
    X = np.array([d.vector() for d in draws], float)
    return X.std(axis=0) > 0 if len(X) else np.zeros(0, bool)


def screen(rms: np.ndarray, draws: Sequence[Perturbation], elems: Sequence[Element], top: int) -> list[dict[str, Any]]:
    """The ``top`` elements by share of the RMS-error variance (see the module docs)."""
    X = np.array([d.vector() for d in draws], float)
    y = np.asarray(rms, float)
    if len(y) < 3 or top < 1:
        return []
    xc = X - X.mean(0)
    yc = y - y.mean()
    sxx = (xc**2).sum(0)
    syy = float((yc**2).sum())
    if syy <= 0:
        return []
    floor = noise_floor(len(y), int((sxx > 0).sum()))
    out = []
    for k, e in enumerate(elems):
        if sxx[k] <= 0:
            continue
        sxy = float(xc[:, k] @ yc)
        r = sxy / math.sqrt(sxx[k] * syy)
        out.append({"element": e.id, "kind": e.kind, "unit": e.unit, "index": k,
                    "effect_mm_per_unit": float(sxy / sxx[k]), "correlation": r, "variance_share": r * r,
                    "above_noise_floor": bool(abs(r) > floor), "perturbation_sd": float(math.sqrt(sxx[k] / len(y)))})
    out.sort(key=lambda d: (-d["variance_share"], d["element"]))
    return out[:top]


def check_perturbations(candidates: Sequence[dict[str, Any]], n_gaps: int, n_layers: int,
                        spec: ToleranceSpec) -> list[Perturbation]:
    """One perturbation per candidate with only that element changed (+1 voxel, or materials +1 SD)."""
    out = []
    for c in candidates:
        k = c["index"]
        gaps, layers, mats = [0] * n_gaps, [0] * n_layers, [0.0, 0.0, 0.0]
        if k < n_gaps:
            gaps[k] = 1
        elif k < n_gaps + n_layers:
            layers[k - n_gaps] = 1
        else:
            m = k - n_gaps - n_layers
            mats[m] = spec.swelling_relative_sd if m == 2 else spec.modulus_relative_sd
        out.append(Perturbation(-2 - k, tuple(gaps), tuple(layers), *mats))
    return out


def attach_checks(candidates: list[dict[str, Any]], checks: Sequence[Perturbation], results: Sequence[Any],
                  nominal_rms: float) -> list[dict[str, Any]]:
    """Add each candidate's measured one-at-a-time effect (mm per unit) and its contribution to the spread
    (``|effect| x`` the perturbation's SD, mm) to it; the candidates come back sorted by contribution."""
    for c, p, r in zip(candidates, checks, results):
        step = 1.0 if c["unit"] == "voxel" else float(p.vector()[c["index"]])
        effect = (float(r.error["rms_mm"]) - nominal_rms) / step
        c["one_at_a_time_mm_per_unit"] = effect
        c["one_at_a_time_step"] = step
        c["contribution_mm"] = abs(effect) * c["perturbation_sd"]
    return sorted(candidates, key=lambda c: (-c["contribution_mm"], c["element"]))
