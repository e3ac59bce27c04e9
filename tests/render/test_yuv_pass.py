"""The YUV 4:2:0 conversion pass on real Mesa EGL and OSMesa (gl_yuv.py, own process each)."""

from __future__ import annotations

from pathlib import Path

import pytest

from render.glrun import run_checks

CHECKS = Path(__file__).with_name("gl_yuv.py")


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_yuv_pass_checks(backend: str) -> None:
    run_checks(CHECKS, backend)
