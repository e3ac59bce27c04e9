"""GPU / NVENC selection (server/stream/hwaccel.py).

Only the NVIDIA GPU is mocked (a fake /dev, /proc and glvnd vendor directory, a stub NVENC probe): everything
else is real, including PyAV's h264_nvenc failing to open on a machine without a GPU and aiortc's H.264 path.
"""

from __future__ import annotations

import fractions
import json
import os
import stat
from pathlib import Path

import av
import numpy as np
import pytest
from aiortc.codecs import get_capabilities
from aiortc.codecs.h264 import H264Decoder, H264Encoder
from aiortc.codecs.vpx import Vp8Encoder
from aiortc.jitterbuffer import JitterFrame
from aiortc.rtcrtpparameters import RTCRtpCodecParameters

from server.rtc.encoders import TunedH264Encoder
from server.stream import hwaccel

HAS_NVIDIA = any(Path("/dev").glob("nvidia[0-9]*"))
no_real_gpu = pytest.mark.skipif(
    HAS_NVIDIA,
    reason="an NVIDIA GPU: this machine has a real one, so the CPU fallback "
    "cannot be observed here (benchmarks/gpu_check.py checks the GPU path)",
)


def fake_gpu_machine(tmp_path: Path, *, vendor_file: bool = True, model: str = "NVIDIA H100 80GB HBM3"):
    """A /dev with nvidia0, a /proc/driver/nvidia with the GPU's model and a glvnd vendor dir."""
    dev = tmp_path / "dev"
    dev.mkdir()
    (dev / "nvidia0").touch()
    (dev / "nvidiactl").touch()
    info = tmp_path / "proc" / "driver" / "nvidia" / "gpus" / "0000:01:00.0" / "information"
    info.parent.mkdir(parents=True)
    info.write_text(f"Model: \t\t {model}\nIRQ:   42\nBus Type:\t PCIe\n")
    vendor_dir = tmp_path / "egl_vendor.d"
    vendor_dir.mkdir()
    if vendor_file:
        (vendor_dir / "10_nvidia.json").write_text(
            json.dumps({"file_format_version": "1.0.0", "ICD": {"library_path": "libEGL_nvidia.so.0"}})
        )
    return {"dev_dir": dev, "proc_dir": tmp_path / "proc", "egl_vendor_dirs": [vendor_dir], "nvidia_smi": None}


def nvidia_libs_load(name: str) -> bool:
    """Stub loader: NVIDIA's EGL loads (as the NVIDIA container runtime provides it); the rest is real."""
    return name == "libEGL_nvidia.so.0" or hwaccel.can_load_library(name)


@pytest.fixture
def restore_aiortc_encoders():
    import aiortc.codecs
    import aiortc.rtcrtpsender

    from server.rtc.encoders import install_encoders
    from server.stream.encoder_tuning import recipe

    yield
    install_encoders(recipe())  # the factory forgets the NVENC choice made here (later sessions are on the CPU)
    aiortc.rtcrtpsender.get_encoder = aiortc.codecs.get_encoder


def codec(mime: str) -> RTCRtpCodecParameters:
    return RTCRtpCodecParameters(mimeType=mime, clockRate=90000, payloadType=97)


def test_probe_encoder_opens_libx264_and_refuses_unknown_codecs() -> None:
    assert hwaccel.probe_encoder("libx264") is None
    assert "no encoder" in hwaccel.probe_encoder("no_such_encoder")


@no_real_gpu
def test_nvenc_probe_fails_on_this_machine() -> None:
    failure = hwaccel.probe_encoder("h264_nvenc")
    assert failure is not None and "h264_nvenc" in failure


@no_real_gpu
def test_this_machine_gets_the_cpu_path() -> None:
    info = hwaccel.detect_hardware()
    assert info.gpu is None
    assert info.h264_encoder == "libx264"
    assert (info.render_backend, info.egl_vendor) == ("egl", "mesa")  # Mesa EGL is installed here
    assert any("no /dev/nvidia<N>" in r for r in info.reasons)


def test_fake_gpu_with_working_nvenc_selects_nvidia_egl_and_nvenc(tmp_path: Path) -> None:
    probed: list[str] = []

    def nvenc_works(name: str) -> str | None:
        probed.append(name)
        return None

    info = hwaccel.detect_hardware(**fake_gpu_machine(tmp_path), probe=nvenc_works, can_load=nvidia_libs_load)
    assert probed == ["h264_nvenc"]
    assert info.gpu == "NVIDIA H100 80GB HBM3"
    assert (info.render_backend, info.egl_vendor, info.h264_encoder) == ("egl", "nvidia", "h264_nvenc")
    assert info.as_labels() == {
        "gpu": "NVIDIA H100 80GB HBM3",
        "render_backend": "egl",
        "egl_vendor": "nvidia",
        "h264_encoder": "h264_nvenc",
    }


@no_real_gpu
def test_fake_gpu_with_the_real_nvenc_probe_falls_back_to_libx264(tmp_path: Path) -> None:
    info = hwaccel.detect_hardware(**fake_gpu_machine(tmp_path), can_load=nvidia_libs_load)
    assert info.gpu == "NVIDIA H100 80GB HBM3"
    assert info.render_backend == "egl" and info.egl_vendor == "nvidia"
    assert info.h264_encoder == "libx264"
    assert any("libx264, because h264_nvenc did not open" in r for r in info.reasons)


def test_fake_gpu_whose_egl_library_does_not_load_renders_on_the_cpu(tmp_path: Path) -> None:
    info = hwaccel.detect_hardware(
        **fake_gpu_machine(tmp_path),
        probe=lambda name: None,
        can_load=lambda name: name != "libEGL_nvidia.so.0" and hwaccel.can_load_library(name),
    )
    assert (info.render_backend, info.egl_vendor) == ("egl", "mesa")
    assert info.h264_encoder == "h264_nvenc"
    assert any("NVIDIA_DRIVER_CAPABILITIES" in r for r in info.reasons)


def test_without_egl_the_cpu_path_uses_osmesa(tmp_path: Path) -> None:
    machine = fake_gpu_machine(tmp_path, vendor_file=False)
    info = hwaccel.detect_hardware(
        **machine, probe=lambda name: None, can_load=lambda name: "EGL" not in name and hwaccel.can_load_library(name)
    )
    assert (info.render_backend, info.egl_vendor) == ("osmesa", "none")
    info = hwaccel.detect_hardware(**machine, probe=lambda name: None, can_load=lambda name: False)
    assert info.render_backend == "egl" and any("install Mesa" in r for r in info.reasons)


def test_fake_gpu_without_the_vendor_file_renders_on_the_cpu(tmp_path: Path) -> None:
    info = hwaccel.detect_hardware(
        **fake_gpu_machine(tmp_path, vendor_file=False), probe=lambda name: "no", can_load=nvidia_libs_load
    )
    assert info.gpu is not None
    assert (info.render_backend, info.egl_vendor, info.h264_encoder) == ("egl", "mesa", "libx264")
    assert any("no NVIDIA EGL vendor file" in r for r in info.reasons)


def test_broken_vendor_file_is_reported_with_its_path(tmp_path: Path) -> None:
    machine = fake_gpu_machine(tmp_path, vendor_file=False)
    (machine["egl_vendor_dirs"][0] / "10_nvidia.json").write_text("{not json")
    info = hwaccel.detect_hardware(**machine, probe=lambda name: None, can_load=nvidia_libs_load)
    assert info.egl_vendor == "mesa"
    assert any("10_nvidia.json: not a glvnd EGL vendor file" in r for r in info.reasons)


def test_gpu_name_comes_from_nvidia_smi_when_present(tmp_path: Path) -> None:
    machine = fake_gpu_machine(tmp_path, model="from /proc")
    smi = tmp_path / "nvidia-smi"
    smi.write_text("#!/bin/sh\n[ \"$1\" = --query-gpu=name ] && echo 'NVIDIA L4' && echo 'NVIDIA L4'\n")
    smi.chmod(smi.stat().st_mode | stat.S_IXUSR)
    machine["nvidia_smi"] = str(smi)
    assert hwaccel.nvidia_gpu_name(machine["dev_dir"], machine["proc_dir"], str(smi)) == "NVIDIA L4"
    failing = tmp_path / "nvidia-smi-broken"
    failing.write_text("#!/bin/sh\necho 'NVIDIA-SMI has failed' >&2\nexit 9\n")
    failing.chmod(failing.stat().st_mode | stat.S_IXUSR)
    assert hwaccel.nvidia_gpu_name(machine["dev_dir"], machine["proc_dir"], str(failing)) == "from /proc"
    os.remove(machine["proc_dir"] / "driver" / "nvidia" / "gpus" / "0000:01:00.0" / "information")
    assert hwaccel.nvidia_gpu_name(machine["dev_dir"], machine["proc_dir"], None) == "NVIDIA GPU (nvidia0)"


def test_device_nodes_other_than_nvidiaN_are_not_a_gpu(tmp_path: Path) -> None:
    (tmp_path / "nvidiactl").touch()
    (tmp_path / "nvidia-uvm").touch()
    assert hwaccel.nvidia_gpu_name(tmp_path, tmp_path, None) is None


def test_configure_encoders_switches_aiortcs_h264_path(restore_aiortc_encoders) -> None:
    import aiortc.rtcrtpsender

    cpu = hwaccel.HardwareInfo(gpu=None, render_backend="osmesa", egl_vendor="mesa", h264_encoder="libx264")
    gpu = hwaccel.HardwareInfo(gpu="NVIDIA L4", render_backend="egl", egl_vendor="nvidia", h264_encoder="h264_nvenc")
    assert hwaccel.configure_encoders(gpu) == "h264_nvenc"
    encoder = aiortc.rtcrtpsender.get_encoder(codec("video/H264"))
    assert type(encoder).__name__ == "HardwareH264Encoder" and isinstance(encoder, H264Encoder)
    assert encoder.codec_name == "h264_nvenc"
    vp8 = aiortc.rtcrtpsender.get_encoder(codec("video/VP8"))
    assert isinstance(vp8, Vp8Encoder) and type(vp8).__name__ == "TunedVp8Encoder"  # the choice leaves VP8 alone
    assert hwaccel.configure_encoders(cpu) == "libx264"
    assert type(aiortc.rtcrtpsender.get_encoder(codec("video/H264"))) is TunedH264Encoder
    with pytest.raises(ValueError, match="h264_encoder 'x265'"):
        hwaccel.configure_encoders(dataclass_replace(cpu, h264_encoder="x265"))
    # what the server negotiates is untouched: H.264 is still offered
    assert any(c.mimeType == "video/H264" for c in get_capabilities("video").codecs)


def dataclass_replace(info: hwaccel.HardwareInfo, **changes: str) -> hwaccel.HardwareInfo:
    import dataclasses

    return dataclasses.replace(info, **changes)


@no_real_gpu
def test_nvenc_encoder_falls_back_to_libx264_mid_stream_and_still_decodes(restore_aiortc_encoders) -> None:
    """The real NVENC open fails here: the stream must continue with libx264, and decode."""
    import aiortc.rtcrtpsender

    hwaccel.configure_encoders(
        hwaccel.HardwareInfo(gpu="fake", render_backend="egl", egl_vendor="nvidia", h264_encoder="h264_nvenc")
    )
    encoder = aiortc.rtcrtpsender.get_encoder(codec("video/H264"))
    decoder = H264Decoder()
    decoded = []
    for i in range(10):
        image = np.full((240, 320, 3), (i * 25) % 256, np.uint8)
        frame = av.VideoFrame.from_ndarray(image, format="rgb24")
        frame.pts, frame.time_base = i * 3000, fractions.Fraction(1, 90000)
        payloads, timestamp = encoder.encode(frame, force_keyframe=(i == 0))
        assert timestamp == i * 3000
        if payloads:
            data = b"".join(_depayload(p) for p in payloads)
            decoded += decoder.decode(JitterFrame(data=data, timestamp=timestamp))
    assert encoder.codec_name == "libx264"
    assert len(decoded) >= 8
    assert (decoded[-1].width, decoded[-1].height) == (320, 240)


def _depayload(payload: bytes) -> bytes:
    from aiortc.codecs.h264 import h264_depayload

    return h264_depayload(payload)


@no_real_gpu
@pytest.mark.timeout(120)
def test_real_aiortc_peers_get_h264_video_through_the_nvenc_path(restore_aiortc_encoders) -> None:
    """Two real aiortc peers in this process: with NVENC chosen, the sender's encoder is HardwareH264Encoder; its
    NVENC open fails here, it falls back to libx264, and the receiver decodes the video."""
    import asyncio

    import aiortc.rtcrtpsender
    from aiortc import RTCPeerConnection, RTCRtpSender, VideoStreamTrack

    from server.stream.ice import enable_loopback_candidates, rtc_configuration

    enable_loopback_candidates()
    hwaccel.configure_encoders(
        hwaccel.HardwareInfo(gpu="fake", render_backend="egl", egl_vendor="nvidia", h264_encoder="h264_nvenc")
    )
    made: list[object] = []
    chosen = aiortc.rtcrtpsender.get_encoder

    def recording_get_encoder(codec: RTCRtpCodecParameters):
        encoder = chosen(codec)
        made.append(encoder)
        return encoder

    aiortc.rtcrtpsender.get_encoder = recording_get_encoder

    class Gradient(VideoStreamTrack):
        async def recv(self) -> av.VideoFrame:
            pts, time_base = await self.next_timestamp()
            image = np.zeros((240, 320, 3), np.uint8)
            image[:, :, 1] = (pts // 3000) % 256
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            frame.pts, frame.time_base = pts, time_base
            return frame

    async def run() -> list[av.VideoFrame]:
        sender_pc, receiver_pc = RTCPeerConnection(rtc_configuration()), RTCPeerConnection(rtc_configuration())
        received: list[av.VideoFrame] = []
        done = asyncio.Event()

        @receiver_pc.on("track")
        def on_track(track) -> None:
            async def pull() -> None:
                while len(received) < 10:
                    received.append(await track.recv())
                done.set()

            asyncio.ensure_future(pull())

        transceiver = sender_pc.addTransceiver(Gradient(), direction="sendonly")
        h264 = [c for c in RTCRtpSender.getCapabilities("video").codecs if c.mimeType == "video/H264"]
        transceiver.setCodecPreferences(h264)
        try:
            await sender_pc.setLocalDescription(await sender_pc.createOffer())
            await receiver_pc.setRemoteDescription(sender_pc.localDescription)
            await receiver_pc.setLocalDescription(await receiver_pc.createAnswer())
            await sender_pc.setRemoteDescription(receiver_pc.localDescription)
            await asyncio.wait_for(done.wait(), 60)
        finally:
            await sender_pc.close()
            await receiver_pc.close()
        return received

    frames = asyncio.run(run())
    assert len(frames) >= 10 and (frames[-1].width, frames[-1].height) == (320, 240)
    assert [type(e).__name__ for e in made] == ["HardwareH264Encoder"]
    assert made[0].codec_name == "libx264"  # NVENC did not open here: the stream went on with libx264
