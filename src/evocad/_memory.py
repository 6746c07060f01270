"""Giving freed memory back to the operating system between the stages of a large build.

glibc keeps freed small and medium blocks in the process's heap; after a stage that made hundreds of MB
of them (OCCT's STEP model, the mechanics solver's per-iteration arrays) the resident set stays that
large, and the next stage's peak stacks on top of it.  :func:`release_memory` trims the heap
(``malloc_trim``).
"""

from __future__ import annotations

import functools
from typing import Any

__all__ = ["release_memory"]


def release_memory() -> bool:
    """Hand freed heap memory back to the operating system (glibc ``malloc_trim``; elsewhere nothing).

    OCCT's STEP model of a large grid is hundreds of MB of small allocations: freed, it stays in the
    process's heap, and the text pass after it would stack its own peak on top (30x30: 1.20 -> 1.10 GB peak,
    measured).  About a millisecond.  Returns whether memory was trimmed."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False


@functools.lru_cache(maxsize=1)
def _malloc_trim() -> Any:
    """glibc's ``malloc_trim``, or None where the C library has none (looked up once)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return getattr(libc, "malloc_trim", None)
