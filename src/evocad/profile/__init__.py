"""Material/printer profiles: the calibrated physics every primitive is sized from.

A profile is a TOML data file (bundled ones live in the repository's ``primitives/`` folder and ship
inside the wheel).  :func:`load_profile` reads and validates one, converting the paper's inches to
millimetres.  Units everywhere: millimetres, degrees, minutes, MPa, g/cm^3.

Fold calibration (paper Table 1)
--------------------------------
The table maps the *distance between stopper disks* (the gap ``g``) to the angle between the bars after
activation, in two columns: ``expected`` (the designers' prediction) and ``real`` (measured).  evocad
interpolates each column with a monotone cubic (PCHIP) in ``g``: exact at the seven table points,
monotone between them.  Inversion (angle -> distance) solves the same interpolant, so the two directions
agree to round-off.

The joint's geometric model (see :mod:`evocad.primitives.fold`) is the arc hinge: a gap of width ``g``
whose bilayer bends with uniform curvature about a bending line stops when the stopper rims meet, at a
fold (turning) angle ``phi = K g / c`` for ``K`` gaps and contact radius ``c`` (bending line to rim).
With the calibration joint's nominal ``c = D/2`` this reproduces the ``expected`` column within 0.62
degree.  The calibration's *correction* is expressed as an effective shift ``delta(g)`` of the bending
line toward the stoppers: ``c_eff = D/2 - delta(g)`` with ``delta(g) = D0/2 - K0 g / phi_table(g)``,
so the model is exact wherever the table is.  Beyond the table (``extrapolate=True``) ``delta`` is held
at the value of the nearest table end and the arc-hinge model continues: the extension is continuous,
monotone and linear in ``g``.  Joints built there are *uncalibrated* and reports say so.

Kinetics (paper Table 2)
------------------------
A first-order swelling model ``f(t) = 1 - exp(-(t - t0) / tau)`` (``f = 0`` before ``t0``) is fitted by
least squares to the table's fold angles divided by the final fold of the hexagon joint.  ``f`` is the
*activation fraction* applied uniformly to every joint and stretch primitive (the paper's "uniformly
sampled" rest-length change).


Package layout: :mod:`.files` (locating and loading), :mod:`.reader` (the validating TOML reader),
:mod:`.specs` (the data classes), :mod:`.calibration` (Table 1 lookup and inverse, kinetics fitting),
:mod:`.core` (:class:`Profile`).
"""

from __future__ import annotations

from .calibration import INCH_MM
from .core import Column, Profile
from .files import DEFAULT_PROFILE, bundled_profiles, load_profile, profile_dirs
from .specs import BarSpec, FoldSpec, Kinetics, LinearSpec, Material, MechanicsSpec, Printer, RingSpec

__all__ = [
    "Profile",
    "Material",
    "Printer",
    "BarSpec",
    "LinearSpec",
    "RingSpec",
    "FoldSpec",
    "Kinetics",
    "MechanicsSpec",
    "Column",
    "load_profile",
    "bundled_profiles",
    "profile_dirs",
    "INCH_MM",
    "DEFAULT_PROFILE",
]
