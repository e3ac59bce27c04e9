"""The renderer on real Mesa EGL and OSMesa: each backend in its own process (see glrun.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from render.glrun import run_checks

CHECKS = Path(__file__).with_name("gl_checks.py")


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_renderer_checks(backend: str) -> None:
    run_checks(CHECKS, backend)
