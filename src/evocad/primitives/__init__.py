"""The primitives: rigid bar, grid node, and the paper's three active primitives.

The names load on first use (:mod:`evocad._lazy`): the parameter checks of :mod:`.fold_choice` and
:mod:`.lever` need no CAD kernel, so a command line can refuse a bad angle before build123d is imported.
"""

from .._lazy import lazy_getattr

_LAZY = {
    "Primitive": ("evocad.primitives._base", "Primitive"),
    "clear_cache": ("evocad.primitives._base", "clear_cache"),
    "Bar": ("evocad.primitives.bar", "Bar"),
    "FoldJoint": ("evocad.primitives.fold", "FoldJoint"),
    "LinearStretch": ("evocad.primitives.linear", "LinearStretch"),
    "CrossNode": ("evocad.primitives.node", "CrossNode"),
    "RingStretch": ("evocad.primitives.ring", "RingStretch"),
    "FoldParams": ("evocad.primitives.params", "FoldParams"),
    "LinearParams": ("evocad.primitives.params", "LinearParams"),
    "RingParams": ("evocad.primitives.params", "RingParams"),
    "PrimitiveParams": ("evocad.primitives.params", "PrimitiveParams"),
    "params_from_dict": ("evocad.primitives.params", "params_from_dict"),
}

__all__ = ["Primitive", "Bar", "CrossNode", "LinearStretch", "RingStretch", "FoldJoint", "clear_cache",
           "FoldParams", "LinearParams", "RingParams", "PrimitiveParams", "params_from_dict"]

__getattr__ = lazy_getattr("evocad.primitives", _LAZY, globals())


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
