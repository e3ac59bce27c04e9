"""The RGBA read and the mesh levels of detail on real Mesa EGL and OSMesa (gl_lod.py, own process each)."""

from __future__ import annotations

from pathlib import Path

import pytest

from render.glrun import run_checks

CHECKS = Path(__file__).with_name("gl_lod.py")


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_lod_render_checks(backend: str) -> None:
    run_checks(CHECKS, backend)
