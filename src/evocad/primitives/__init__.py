"""The primitives: rigid bar, grid node, and the paper's three active primitives."""

from ._base import Primitive, clear_cache
from .bar import Bar
from .fold import FoldJoint
from .linear import LinearStretch
from .node import CrossNode
from .params import FoldParams, LinearParams, PrimitiveParams, RingParams, params_from_dict
from .ring import RingStretch

__all__ = ["Primitive", "Bar", "CrossNode", "LinearStretch", "RingStretch", "FoldJoint", "clear_cache",
           "FoldParams", "LinearParams", "RingParams", "PrimitiveParams", "params_from_dict"]
