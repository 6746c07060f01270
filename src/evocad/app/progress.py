"""A small progress display for long jobs: a bar on a terminal, plain stage lines otherwise (stderr)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Stages with an optional fraction inside each: ``stage(name)``, ``update(done, total)``, ``done()``."""

    def __init__(self, title: str, stages: int, stream: TextIO | None = None, enabled: bool = True, width: int = 24):
        self.title = title
        self.stages = max(1, stages)
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.width = width
        self.index = 0
        self.name = ""
        self.t0 = time.perf_counter()
        self.t_stage = self.t0
        self._last = 0.0

    def stage(self, name: str) -> None:
        self.index += 1
        self.name = name
        self.t_stage = time.perf_counter()
        if not self.enabled:
            return
        if self.tty:
            self._draw(0.0)
        else:
            print(f"{self.title}: [{self.index}/{self.stages}] {name}", file=self.stream, flush=True)

    def update(self, done: int, total: int) -> None:
        if not (self.enabled and self.tty) or total <= 0:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and done < total:
            return
        self._last = now
        self._draw(done / total)

    def _draw(self, frac: float) -> None:
        overall = (self.index - 1 + frac) / self.stages
        n = int(round(overall * self.width))
        bar = "#" * n + "-" * (self.width - n)
        el = time.perf_counter() - self.t0
        self.stream.write(f"\r{self.title} [{bar}] {self.index}/{self.stages} {self.name:<28.28s} {el:6.1f} s")
        self.stream.flush()

    def done(self, message: str = "done") -> float:
        el = time.perf_counter() - self.t0
        if self.enabled:
            if self.tty:
                self.stream.write(f"\r{self.title} [{'#' * self.width}] {message} in {el:.1f} s{' ' * 30}\n")
                self.stream.flush()
            else:
                print(f"{self.title}: {message} in {el:.1f} s", file=self.stream, flush=True)
        return el
