"""Hardware selection: an NVIDIA GPU's EGL for rendering and NVENC for H.264, else the CPU (Mesa, libx264).

``detect_hardware()`` looks for an NVIDIA GPU (device nodes ``/dev/nvidia<N>``, its name from ``nvidia-smi``
or ``/proc/driver/nvidia``), for NVIDIA's EGL behind libglvnd (the vendor file ``10_nvidia.json`` and the
library it names), and probes PyAV's ``h264_nvenc`` by really opening an encoder and encoding one frame.
Anything missing falls back to the CPU path, and ``HardwareInfo.reasons`` says why.
``configure_encoders(info)`` then makes the RTC seam's encoder factory use NVENC for H.264 (or libx264 with
server/stream/encoder_tuning.py's settings).

Every probe is a parameter, so that tests can point the detector at a fake ``/dev`` and a stub codec probe:
that is the only thing mocked (there is no NVIDIA GPU on the CI machines).

Run ``python -m server.stream.hwaccel`` to print what this machine would get, as JSON.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import fractions
import json
import logging
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

NVENC = "h264_nvenc"
X264 = "libx264"
EGL_VENDOR_DIRS = (Path("/etc/glvnd/egl_vendor.d"), Path("/usr/share/glvnd/egl_vendor.d"))
#: NVENC settings for interactive streaming: fastest preset, ultra-low-latency tuning, no B-frames and no
#: look-ahead (zerolatency, delay 0), constant bitrate, and an IDR whenever aiortc asks for a key frame.
NVENC_OPTIONS = {
    "preset": "p1",
    "tune": "ull",
    "zerolatency": "1",
    "delay": "0",
    "rc": "cbr",
    "forced-idr": "1",
    "profile": "baseline",
}


@dataclass(frozen=True)
class HardwareInfo:
    """What the server renders and encodes with.

    gpu: the NVIDIA GPU's name, or None when there is none. render_backend: the PyOpenGL platform for the
    renderer, ``"egl"`` or ``"osmesa"`` (``PYOPENGL_PLATFORM``). egl_vendor: the EGL that libglvnd would
    dispatch to: ``"nvidia"`` (then render_backend is ``"egl"``), ``"mesa"`` (llvmpipe on the CPU), or
    ``"none"`` when libEGL does not load. h264_encoder: the PyAV encoder behind aiortc's H.264 path,
    ``"h264_nvenc"`` or ``"libx264"``. reasons: one line per decision, for the log.
    """

    gpu: str | None
    render_backend: str
    egl_vendor: str
    h264_encoder: str
    reasons: tuple[str, ...] = ()

    def as_labels(self) -> dict[str, str]:
        """String labels for a Prometheus Info metric (``gpu`` is ``"none"`` without a GPU)."""
        return {
            "gpu": self.gpu or "none",
            "render_backend": self.render_backend,
            "egl_vendor": self.egl_vendor,
            "h264_encoder": self.h264_encoder,
        }

    def summary(self) -> str:
        """One line for the start-up log."""
        return (
            f"gpu={self.gpu or 'none'} render_backend={self.render_backend} egl_vendor={self.egl_vendor} "
            f"h264_encoder={self.h264_encoder}"
        )


# ---------------------------------------------------------------------------------------------- probes
def can_load_library(name: str) -> bool:
    """True when the dynamic loader can open the shared library ``name`` (a soname or a path)."""
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def probe_encoder(codec_name: str, width: int = 256, height: int = 256) -> str | None:
    """Open PyAV encoder ``codec_name`` and encode one frame. None when that works, else why it did not.

    This is the only reliable test for NVENC: the PyAV wheels always carry ``h264_nvenc``, but opening it
    needs the driver's libcuda and libnvidia-encode (NVIDIA_DRIVER_CAPABILITIES video,compute in a container)
    and a free encoder session.
    """
    import av
    import numpy as np

    if codec_name not in av.codecs_available:
        return f"PyAV has no encoder {codec_name!r}"
    try:
        context = av.CodecContext.create(codec_name, "w")
        context.width, context.height = width, height
        context.pix_fmt = "yuv420p"
        context.time_base = fractions.Fraction(1, 30)
        context.framerate = fractions.Fraction(30, 1)
        context.bit_rate = 1_000_000
        if codec_name == NVENC:
            context.options = dict(NVENC_OPTIONS)
        context.open()
        frame = av.VideoFrame.from_ndarray(np.zeros((height, width, 3), np.uint8), format="rgb24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = 0
        packets = list(context.encode(frame)) + list(context.encode(None))
    except (av.FFmpegError, OSError, ValueError) as exc:
        return f"{codec_name} did not open: {exc}"
    if not packets:
        return f"{codec_name} opened but returned no packet for a frame"
    return None


def nvidia_gpu_name(
    dev_dir: Path, proc_dir: Path, nvidia_smi: str | None = "nvidia-smi", timeout_s: float = 10.0
) -> str | None:
    """The first NVIDIA GPU's name, or None when ``dev_dir`` has no ``nvidia<N>`` device node."""
    nodes = sorted(p.name for p in dev_dir.glob("nvidia[0-9]*") if p.name[len("nvidia") :].isdigit())
    if not nodes:
        return None
    names = [line.strip() for line in (query_nvidia_smi("name", nvidia_smi, timeout_s) or "").splitlines()]
    if names := [n for n in names if n]:
        return names[0]
    return next((m for m in proc_gpu_models(proc_dir) if m), f"NVIDIA GPU ({nodes[0]})")


def query_nvidia_smi(fields: str, nvidia_smi: str | None = "nvidia-smi", timeout_s: float = 10.0) -> str | None:
    """``nvidia-smi --query-gpu=FIELDS --format=csv,noheader``'s output; None when it is not on the PATH, fails or
    does not answer within ``timeout_s``."""
    smi = shutil.which(nvidia_smi) if nvidia_smi else None
    if not smi:
        return None
    try:
        out = subprocess.run(
            [smi, f"--query-gpu={fields}", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        log.debug("nvidia-smi failed: %s", exc)
        return None
    return out.stdout if out.returncode == 0 else None


def proc_gpu_models(proc_dir: Path) -> list[str | None]:
    """The Model line of each ``/proc/driver/nvidia/gpus/*/information``, in bus order (None where it has none)."""
    models: list[str | None] = []
    for info in sorted((proc_dir / "driver" / "nvidia" / "gpus").glob("*/information")):
        model = None
        for line in info.read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "Model" and value.strip():
                model = value.strip()
                break
        models.append(model)
    return models


def nvidia_egl_library(vendor_dirs: Sequence[Path]) -> tuple[str | None, str]:
    """The library named by NVIDIA's glvnd EGL vendor file, and where it was found (or why not)."""
    for directory in vendor_dirs:
        for path in sorted(directory.glob("*nvidia*.json")):
            try:
                library = json.loads(path.read_text())["ICD"]["library_path"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                return None, f"{path}: not a glvnd EGL vendor file ({exc})"
            return str(library), str(path)
    return None, f"no NVIDIA EGL vendor file in {', '.join(str(d) for d in vendor_dirs)}"


# ---------------------------------------------------------------------------------------------- detection
def detect_hardware(
    *,
    dev_dir: Path = Path("/dev"),
    proc_dir: Path = Path("/proc"),
    egl_vendor_dirs: Sequence[Path] = EGL_VENDOR_DIRS,
    nvidia_smi: str | None = "nvidia-smi",
    probe: Callable[[str], str | None] = probe_encoder,
    can_load: Callable[[str], bool] = can_load_library,
) -> HardwareInfo:
    """Pick the render backend and the H.264 encoder for this machine (see the module docstring)."""
    reasons: list[str] = []
    gpu = nvidia_gpu_name(dev_dir, proc_dir, nvidia_smi)
    reasons.append(f"GPU: {gpu}" if gpu else f"GPU: none (no {dev_dir}/nvidia<N> device node)")

    backend, vendor = "", "none"
    if gpu:
        library, where = nvidia_egl_library(egl_vendor_dirs)
        if library and can_load(library):
            backend, vendor = "egl", "nvidia"
            reasons.append(f"render: NVIDIA EGL ({library}, vendor file {where})")
        elif library:
            reasons.append(
                f"render: {library} (from {where}) does not load; the container needs "
                "NVIDIA_DRIVER_CAPABILITIES with 'graphics'; using the CPU"
            )
        else:
            reasons.append(f"render: {where}; using the CPU")
    if not backend:
        osmesa = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
        if can_load("libEGL.so.1"):
            backend, vendor = "egl", "mesa"
            reasons.append("render: Mesa EGL on the CPU (llvmpipe)")
        elif can_load(osmesa):
            backend = "osmesa"
            reasons.append("render: OSMesa on the CPU (libEGL.so.1 does not load)")
        else:
            backend = "egl"
            reasons.append("render: neither libEGL.so.1 nor OSMesa loads; install Mesa (libegl1 libosmesa6)")

    encoder = X264
    if gpu:
        failure = probe(NVENC)
        if failure is None:
            encoder = NVENC
            reasons.append("encode: h264_nvenc opened and encoded a test frame")
        else:
            reasons.append(f"encode: libx264, because {failure}")
    else:
        reasons.append("encode: libx264 (no NVIDIA GPU, NVENC not probed)")
    return HardwareInfo(
        gpu=gpu, render_backend=backend, egl_vendor=vendor, h264_encoder=encoder, reasons=tuple(reasons)
    )


# ---------------------------------------------------------------------------------------------- aiortc
def open_nvenc_codec(width: int, height: int, bitrate_bps: int, fps: int) -> object:
    """An opened PyAV ``h264_nvenc`` context for ``width`` x ``height`` at ``bitrate_bps`` and ``fps`` frames a
    second, with :data:`NVENC_OPTIONS` (raises av.FFmpegError, OSError or ValueError when NVENC cannot open)."""
    import av

    codec = av.CodecContext.create(NVENC, "w")
    codec.width, codec.height = width, height
    codec.bit_rate = bitrate_bps
    codec.pix_fmt = "yuv420p"
    codec.framerate = fractions.Fraction(fps, 1)
    codec.time_base = fractions.Fraction(1, fps)
    codec.options = dict(NVENC_OPTIONS)
    codec.open()
    return codec


def configure_encoders(info: HardwareInfo) -> str:
    """Make aiortc's H.264 path use ``info.h264_encoder``; return the PyAV encoder name now in use.

    The RTC seam's encoder factory (server/rtc/encoders.py, aiortc's ``get_encoder``) makes every H.264 stream's
    encoder: with NVENC, one that opens :func:`open_nvenc_codec` and falls back to libx264 for good when it fails;
    with libx264, server/stream/encoder_tuning.py's (a VBV at the stream's frame rate). VP8 and the other codecs
    are unchanged by the choice. Calling it again with either choice is safe."""
    from server.rtc.encoders import install_encoders
    from server.stream.encoder_tuning import recipe

    if info.h264_encoder == NVENC:
        install_encoders(recipe((NVENC, open_nvenc_codec)))
    elif info.h264_encoder == X264:
        install_encoders(recipe())
    else:
        raise ValueError(f"h264_encoder {info.h264_encoder!r}: expected {NVENC!r} or {X264!r}")
    return info.h264_encoder


def main() -> int:
    info = detect_hardware()
    print(json.dumps(dataclasses.asdict(info), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
