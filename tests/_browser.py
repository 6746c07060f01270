"""Headless chromium through playwright, for tests that look at pages for real.

``playwright install`` cannot download browsers here, so the system chromium (Debian package
``chromium``; CI installs it) is used through ``executable_path``; ``$EVOCAD_CHROMIUM`` overrides.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import time
from typing import Iterator

import pytest

CHROMIUM = os.environ.get("EVOCAD_CHROMIUM") or next(
    (p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p), None)
ARGS = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--ignore-gpu-blocklist"]


def needs_browser():
    """Skip unless playwright and a chromium executable are available."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("playwright is not installed (it is in the 'test' extra)")
    if CHROMIUM is None:
        pytest.skip("no chromium on PATH (CI installs the Debian package 'chromium')")


@contextlib.contextmanager
def browser() -> Iterator[object]:
    """A headless chromium (playwright Browser)."""
    needs_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def standalone_viewer() -> Iterator[int]:
    """``python -m ocp_viewer --port N`` running for the block; yields N."""
    pytest.importorskip("ocp_viewer", reason="ocp_viewer (pip) is in the 'test' extra")
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "ocp_viewer", "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(200):
            try:
                socket.create_connection(("127.0.0.1", port), 0.2).close()
                break
            except OSError:
                if proc.poll() is not None:
                    pytest.fail("ocp_viewer exited at start")
                time.sleep(0.05)
        yield port
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            proc.kill()
