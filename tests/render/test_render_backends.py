"""The renderer on real Mesa EGL and OSMesa: each backend in its own process (see conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

CHECKS = Path(__file__).with_name("gl_checks.py")


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_renderer_checks(backend: str, run_gl_checks) -> None:
    run_gl_checks(CHECKS, backend)
