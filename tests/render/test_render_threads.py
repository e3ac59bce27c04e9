"""Render threads that parse no Python, on real Mesa EGL and OSMesa (gl_threads.py, own process each)."""

from __future__ import annotations

from pathlib import Path

import pytest

from render.glrun import run_checks

CHECKS = Path(__file__).with_name("gl_threads.py")


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_render_thread_checks(backend: str) -> None:
    run_checks(CHECKS, backend)
