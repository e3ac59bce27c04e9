"""Backend selection errors name what is missing (no GL is loaded: only the failure paths run here)."""

from __future__ import annotations

import pytest

from server.render import backend
from server.render.backend import Libraries, RendererUnavailable, probe_egl, probe_osmesa, select_backend

MISSING = Libraries(egl=("libEGL-not-here.so.1",), osmesa=("libOSMesa-not-here.so.8",))


@pytest.fixture()
def gl_not_imported(monkeypatch: pytest.MonkeyPatch) -> None:
    # other tests in this process may have imported PyOpenGL; these checks are about the probing that runs first
    monkeypatch.setattr(backend, "_loaded_platform", lambda: None)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)


def test_probe_names_the_missing_libraries() -> None:
    egl = probe_egl(MISSING)
    osmesa = probe_osmesa(MISSING)
    assert egl is not None and "libEGL-not-here.so.1" in egl and "libegl1" in egl
    assert osmesa is not None and "libOSMesa-not-here.so.8" in osmesa and "libosmesa6" in osmesa


def test_auto_with_nothing_available_lists_both(gl_not_imported: None) -> None:
    with pytest.raises(RendererUnavailable) as info:
        select_backend("auto", MISSING)
    message = str(info.value)
    assert "no off-screen OpenGL backend works" in message and "EGL:" in message and "OSMesa:" in message


def test_explicit_backend_missing(gl_not_imported: None) -> None:
    with pytest.raises(RendererUnavailable, match="OSMesa: none of libOSMesa-not-here.so.8"):
        select_backend("osmesa", MISSING)


def test_unknown_backend_name() -> None:
    with pytest.raises(RendererUnavailable, match="unknown render backend 'vulkan'"):
        select_backend("vulkan")


def test_the_real_libraries_probe_clean_here() -> None:
    # this machine has Mesa EGL and OSMesa installed (scripts/install.sh): the probes must find them
    assert probe_egl() is None
    assert probe_osmesa() is None
