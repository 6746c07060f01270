"""Checking a Dask scheduler address before connecting to it (pure Python)."""

from __future__ import annotations

__all__ = ["check_scheduler_address", "PROTOCOLS"]

PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx", "inproc")


def check_scheduler_address(address: object) -> str:
    """``address`` stripped, if it looks like a Dask scheduler address (``[PROTOCOL://]HOST:PORT``, or
    ``inproc://...``); else :class:`ValueError` saying what is valid."""
    if not isinstance(address, str) or not address.strip() or any(c.isspace() for c in address.strip()):
        raise ValueError(f"{address!r} is not a Dask scheduler address; valid: [PROTOCOL://]HOST:PORT, e.g. tcp://10.0.0.5:8786")
    s = address.strip()
    proto, sep, rest = s.partition("://")
    if not sep:
        proto, rest = "tcp", s
    if proto not in PROTOCOLS:
        raise ValueError(f"{s!r} uses an unknown protocol {proto!r}; valid: {', '.join(p + '://' for p in PROTOCOLS)}")
    if proto == "inproc":
        return s
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{s!r} is not HOST:PORT with a port 1..65535; valid: e.g. tcp://10.0.0.5:8786")
    return s
