"""Choosing and starting the off-screen OpenGL backend: EGL (NVIDIA, or Mesa llvmpipe) or OSMesa.

PyOpenGL reads ``PYOPENGL_PLATFORM`` once, when it is first imported, so one process uses one backend. This
module probes the native libraries with ctypes BEFORE PyOpenGL is imported, sets ``PYOPENGL_PLATFORM`` for the
first backend that works, and refuses (with a message saying so) to switch later in the same process.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from dataclasses import dataclass

BACKENDS = ("egl", "osmesa")
_APT_HINT = {
    "egl": "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (or an NVIDIA driver with EGL)",
    "osmesa": "apt-get install libosmesa6",
}
_EGL_PLATFORM_DEVICE_EXT = 0x313F


class RendererUnavailable(RuntimeError):
    """No requested OpenGL backend can start here; the message names what is missing."""


@dataclass(frozen=True)
class Libraries:
    """Shared-library names tried for each backend, in order."""

    egl: tuple[str, ...] = ("libEGL.so.1", "libEGL.so")
    osmesa: tuple[str, ...] = ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")


def _open(names: tuple[str, ...]) -> ctypes.CDLL | None:
    for name in names:
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    return None


def probe_egl(libs: Libraries = Libraries()) -> str | None:
    """None when an EGL display can be initialised headless; else why not."""
    lib = _open(libs.egl)
    if lib is None:
        return f"EGL: none of {', '.join(libs.egl)} could be loaded ({_APT_HINT['egl']})"
    get_proc = lib.eglGetProcAddress
    get_proc.restype = ctypes.c_void_p
    get_proc.argtypes = [ctypes.c_char_p]
    query_ptr = get_proc(b"eglQueryDevicesEXT")
    display_ptr = get_proc(b"eglGetPlatformDisplayEXT")
    lib.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    if query_ptr and display_ptr:
        query = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_int))(query_ptr)
        n = ctypes.c_int(0)
        if not query(0, None, ctypes.byref(n)) or n.value < 1:
            return f"EGL: {libs.egl[0]} loads but reports no EGL device ({_APT_HINT['egl']})"
        devices = (ctypes.c_void_p * n.value)()
        query(n.value, devices, ctypes.byref(n))
        device_id = int(os.environ.get("EGL_DEVICE_ID", "0"))
        if device_id >= n.value:
            return f"EGL: EGL_DEVICE_ID={device_id} but only {n.value} EGL devices exist"
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(display_ptr)
        # probing one device (EGL_DEVICE_ID, default 0) tells whether EGL works at all here
        display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[device_id], None)
    else:
        lib.eglGetDisplay.restype = ctypes.c_void_p
        lib.eglGetDisplay.argtypes = [ctypes.c_void_p]
        display = lib.eglGetDisplay(None)
    if not display:
        return "EGL: no EGL display could be opened"
    major, minor = ctypes.c_int(), ctypes.c_int()
    if not lib.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
        return "EGL: eglInitialize failed on the display (no usable driver?)"
    # no eglTerminate: the display is per device and process-wide, and terminating it would break every live
    # context on it (another Renderer's); pyrender initialises the same display again, which is a no-op
    return None


def probe_osmesa(libs: Libraries = Libraries()) -> str | None:
    """None when libOSMesa with OSMesaCreateContextAttribs loads; else why not."""
    lib = _open(libs.osmesa)
    if lib is None:
        return f"OSMesa: none of {', '.join(libs.osmesa)} could be loaded ({_APT_HINT['osmesa']})"
    if not hasattr(lib, "OSMesaCreateContextAttribs"):
        return "OSMesa: the library lacks OSMesaCreateContextAttribs (Mesa too old for a core-profile context)"
    return None


def _loaded_platform() -> str | None:
    """The backend PyOpenGL was already imported for in this process, or None if it was not imported."""
    if "OpenGL.platform" not in sys.modules and "OpenGL.GL" not in sys.modules:
        return None
    return os.environ.get("PYOPENGL_PLATFORM", "(default: GLX)").lower()


def select_backend(requested: str = "auto", libs: Libraries = Libraries()) -> str:
    """Pick the backend ("egl" | "osmesa") for ``requested`` ("auto" tries EGL, then OSMesa).

    Sets PYOPENGL_PLATFORM when PyOpenGL is not imported yet. Raises RendererUnavailable naming what is
    missing.
    """
    if requested not in ("auto", *BACKENDS):
        raise RendererUnavailable(f"unknown render backend {requested!r}: choose auto, egl or osmesa")
    candidates = list(BACKENDS) if requested == "auto" else [requested]
    loaded = _loaded_platform()
    if loaded is not None:
        if loaded in candidates:
            return loaded
        raise RendererUnavailable(
            f"backend {requested!r} requested, but this process already imported PyOpenGL for {loaded!r} "
            "(PYOPENGL_PLATFORM is read once at import): use that backend here, or another process"
        )
    problems = []
    for name in candidates:
        problem = probe_egl(libs) if name == "egl" else probe_osmesa(libs)
        if problem is None:
            os.environ["PYOPENGL_PLATFORM"] = name
            return name
        problems.append(problem)
    raise RendererUnavailable("no off-screen OpenGL backend works here: " + "; ".join(problems))


_EGL_EXTENSIONS = 0x3055


def pick_hardware(hardware: list, gpu_index: str | None):
    """The hardware EGL device for a worker given ``VVCAST_GPU_INDEX`` (``gpu_index``, nvidia-smi's index; the
    box's front sets it with CUDA_VISIBLE_DEVICES, server/web/box/gpus.py): the only one when the driver shows
    just that GPU, else that index among the hardware devices, else the first. None when there is none."""
    if not hardware:
        return None
    if gpu_index is not None and gpu_index.isdigit() and len(hardware) > 1 and int(gpu_index) < len(hardware):
        return hardware[int(gpu_index)]
    return hardware[0]


def _pick_egl_device(egl):  # egl: pyrender.platforms.egl
    """EGL_DEVICE_ID when set; else the hardware device (an NVIDIA GPU) VVCAST_GPU_INDEX names, or the first one;
    else Mesa's software device."""
    if "EGL_DEVICE_ID" in os.environ:
        return egl.get_device_by_index(int(os.environ["EGL_DEVICE_ID"]))
    if egl._eglQueryDevicesEXT is None:
        return egl.get_default_device()
    devices = egl.query_devices()
    hardware = []
    for device in devices:
        extensions = egl._eglQueryDeviceStringEXT(device._display, _EGL_EXTENSIONS) or b""
        if b"EGL_MESA_device_software" not in extensions:
            hardware.append(device)
    return pick_hardware(hardware, os.environ.get("VVCAST_GPU_INDEX")) or devices[0]


def create_context(backend: str, width: int, height: int):  # -> pyrender.platforms.base.Platform
    """Create and make current an OpenGL >= 3.3 core context on ``backend`` (via pyrender's platforms)."""
    try:
        if backend == "egl":
            from pyrender.platforms import egl

            platform = egl.EGLPlatform(width, height, device=_pick_egl_device(egl))
        else:
            from pyrender.platforms.osmesa import OSMesaPlatform

            platform = OSMesaPlatform(width, height)
        platform.init_context()
        platform.make_current()
    except Exception as exc:  # context creation failures come as AssertionError, GLError, ImportError, ...
        raise RendererUnavailable(
            f"{backend}: creating an OpenGL context failed ({type(exc).__name__}: {exc}); {_APT_HINT[backend]}"
        ) from None
    return platform


def release_context(backend: str, platform) -> None:
    """Destroy the context made by :func:`create_context`, leaving other renderers' contexts working.

    pyrender's EGL ``delete_context`` also calls eglTerminate, which would kill every context on the shared
    EGL display in this process; this destroys only our context.
    """
    if backend == "egl":
        from OpenGL import EGL

        display, context = platform._egl_display, platform._egl_context
        if display is not None and context is not None:
            EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
            EGL.eglDestroyContext(display, context)
        platform._egl_context = None
        platform._egl_display = None
    else:
        platform.delete_context()
