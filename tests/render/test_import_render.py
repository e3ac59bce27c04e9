"""Imported captures on real Mesa EGL and OSMesa: point splats, vertex colours (gl_import.py, own process each)."""

from __future__ import annotations

from pathlib import Path

import pytest

from render.glrun import run_checks

CHECKS = Path(__file__).with_name("gl_import.py")


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_import_render_checks(backend: str) -> None:
    run_checks(CHECKS, backend)
