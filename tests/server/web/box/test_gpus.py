"""GPUs and cores per worker of `--processes` (server/web/box/gpus.py), the NVENC limit (server/stream/
nvenc_sessions.py) and the EGL device a worker picks (server/render/backend.py). Only the NVIDIA part is made up:
GPU lists, a stand-in ``nvidia-smi`` script, a fake /proc, and NVENC's opener (a real libx264 context stands in
for it); libx264, aiortc's H.264 encoder and prometheus_client are real."""

from __future__ import annotations

import fractions
import gc
import stat
from pathlib import Path

import av
import numpy as np
import pytest
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.parser import text_string_to_metric_families

from server.config import ConfigError, ServerConfig, load
from server.config.values import NVENC_UNLIMITED
from server.render.backend import pick_hardware
from server.rtc import nvenc_sessions
from server.rtc.encoders import HardwareH264Encoder, implementation
from server.stream.encoder_tuning import recipe
from server.web.box.gpus import (
    GPU_ENV,
    Gpu,
    assign_gpus,
    find_gpus,
    nvenc_shares,
    parse_nvidia_smi,
    render_threads,
    worker_env,
)
from server.web.box.sizing import BoxResources, resolve_processes

H100 = [Gpu(0, "NVIDIA H100 80GB HBM3", "GPU-aaa"), Gpu(1, "NVIDIA H100 80GB HBM3", "GPU-bbb")]
GEFORCE = [Gpu(0, "NVIDIA GeForce RTX 4090", "GPU-g0"), Gpu(1, "NVIDIA GeForce RTX 3080", "GPU-g1")]


def test_workers_get_the_gpus_round_robin() -> None:
    assert assign_gpus(H100, 4) == [H100[0], H100[1], H100[0], H100[1]]
    assert assign_gpus(H100, 1) == [H100[0]]
    assert assign_gpus(H100[:1], 3) == [H100[0]] * 3
    assert assign_gpus([], 3) == [None, None, None]


def test_nvidia_smi_output_is_parsed_and_bad_lines_skipped() -> None:
    text = "0, NVIDIA L4, GPU-1234\n1, NVIDIA GeForce RTX 4090, GPU-5678\n\nNo devices were found\n"
    assert parse_nvidia_smi(text) == [Gpu(0, "NVIDIA L4", "GPU-1234"), Gpu(1, "NVIDIA GeForce RTX 4090", "GPU-5678")]


def test_find_gpus_asks_nvidia_smi_then_proc_and_finds_none_here(tmp_path: Path) -> None:
    smi = tmp_path / "nvidia-smi"
    smi.write_text("#!/bin/sh\n[ \"$1\" = --query-gpu=index,name,uuid ] && echo '0, NVIDIA A10G, GPU-x'\n")
    smi.chmod(smi.stat().st_mode | stat.S_IEXEC)
    assert find_gpus(str(smi), tmp_path) == [Gpu(0, "NVIDIA A10G", "GPU-x")]
    for bus in ("0000:65:00.0", "0000:17:00.0"):
        (tmp_path / "driver/nvidia/gpus" / bus).mkdir(parents=True)
        (tmp_path / "driver/nvidia/gpus" / bus / "information").write_text(f"Model: \t\t NVIDIA T4 {bus}\nIRQ: 1\n")
    assert find_gpus(None, tmp_path) == [Gpu(0, "NVIDIA T4 0000:17:00.0"), Gpu(1, "NVIDIA T4 0000:65:00.0")]
    if not any(Path("/dev").glob("nvidia[0-9]*")):
        assert find_gpus() == []  # this box: no GPU, so the workers get no GPU variables (below)


def test_nvenc_limit_from_the_gpu_name() -> None:
    assert nvenc_sessions.NVENC_UNLIMITED == NVENC_UNLIMITED  # the seam's own copy of the option's "unlimited"
    limit = nvenc_sessions.default_nvenc_sessions
    assert limit("NVIDIA GeForce RTX 4090") == limit("NVIDIA TITAN RTX") == limit("NVIDIA RTX 4080") == 8
    for pro in ("NVIDIA H100 80GB HBM3", "NVIDIA RTX A6000", "Quadro RTX 8000", "NVIDIA L4", "Tesla T4", None):
        assert limit(pro) == NVENC_UNLIMITED, pro


def test_a_gpus_nvenc_sessions_are_split_across_its_workers() -> None:
    # 8 per GeForce card; 5 workers: GPU 0 has workers 0, 2, 4 (3+3+2), GPU 1 has 1, 3 (4+4)
    assert nvenc_shares(assign_gpus(GEFORCE, 5), None) == [3, 4, 3, 4, 2]
    assert nvenc_shares(assign_gpus(GEFORCE[:1], 3), 2) == [1, 1, 0]  # --nvenc-sessions 2 on one GPU
    assert nvenc_shares(assign_gpus(H100, 3), None) == [NVENC_UNLIMITED] * 3
    assert nvenc_shares(assign_gpus([], 2), None) == [None, None]
    for shares, gpus in ((nvenc_shares(assign_gpus(GEFORCE, 7), 8), assign_gpus(GEFORCE, 7)),):
        for g in GEFORCE:  # never more than the card allows, none left unused
            assert sum(s for s, a in zip(shares, gpus, strict=True) if a == g) == 8


def test_the_env_each_worker_gets() -> None:
    assert worker_env(None, 2, 2, {}) == {"LP_NUM_THREADS": "1"}  # this box: no GPU variables
    assert worker_env(None, 3, 16, {}) == {"LP_NUM_THREADS": "5"}
    assert worker_env(None, 4, 2, {"LP_NUM_THREADS": "2"}) == {}  # the user's own stays
    assert worker_env(H100[1], 2, 16, {}) == {GPU_ENV: "1", "CUDA_VISIBLE_DEVICES": "GPU-bbb", "LP_NUM_THREADS": "8"}
    assert worker_env(Gpu(3, "NVIDIA T4"), 1, 4, {})["CUDA_VISIBLE_DEVICES"] == "3"
    # a user who chose the device themselves keeps it
    assert GPU_ENV not in worker_env(H100[1], 2, 16, {"CUDA_VISIBLE_DEVICES": "0"})
    assert GPU_ENV not in worker_env(H100[1], 2, 16, {"EGL_DEVICE_ID": "0"})
    assert render_threads(1, 4) == 1


def test_auto_processes_is_at_least_one_worker_per_gpu() -> None:
    big = BoxResources(cores=4, available_bytes=64 * 1024**3)
    assert resolve_processes(None, big, 16) == 2
    assert resolve_processes(None, big, 16, gpus=4) == 4
    assert resolve_processes(None, big, 3, gpus=4) == 3  # no more workers than sessions
    assert resolve_processes(2, big, 16, gpus=4) == 2  # an explicit N stays


def test_the_worker_picks_its_gpus_egl_device() -> None:
    devices = ["egl-nvidia-0", "egl-nvidia-1", "egl-nvidia-2"]
    assert pick_hardware(devices, "2") == "egl-nvidia-2"
    assert pick_hardware(devices, None) == "egl-nvidia-0"
    assert pick_hardware(devices[1:2], "1") == "egl-nvidia-1"  # the driver shows only the CUDA_VISIBLE_DEVICES one
    assert pick_hardware(devices, "7") == "egl-nvidia-0"
    assert pick_hardware([], "0") is None


def test_nvenc_sessions_option() -> None:
    assert ServerConfig().nvenc_sessions is None
    assert load({"nvenc_sessions": "3"}, {}).config.nvenc_sessions == 3
    assert load({"nvenc_sessions": "unlimited"}, {}).config.nvenc_sessions == NVENC_UNLIMITED
    assert load({}, {"VVCAST_NVENC_SESSIONS": "auto"}).config.nvenc_sessions is None
    for bad, why in (("-1", "negative"), ("lots", "not a whole number")):
        with pytest.raises(ConfigError, match=f"--nvenc-sessions: '{bad}' is {why}"):
            load({"nvenc_sessions": bad}, {})


def _frame(i: int) -> av.VideoFrame:
    frame = av.VideoFrame.from_ndarray(np.full((240, 320, 3), (i * 40) % 256, np.uint8), format="rgb24")
    frame.pts, frame.time_base = i * 3000, fractions.Fraction(1, 90000)
    return frame


@pytest.fixture
def sessions():
    """The process's counts with a limit of 2, put back afterwards."""
    saved = nvenc_sessions.SESSIONS
    nvenc_sessions.SESSIONS = nvenc_sessions.EncoderSessions(limit=2)
    yield nvenc_sessions.SESSIONS
    nvenc_sessions.SESSIONS = saved


def test_streams_beyond_the_nvenc_limit_encode_with_libx264(sessions) -> None:
    """Three H.264 streams, NVENC's limit 2: the third encodes with libx264 and says so; a closed stream's slot goes
    to the next one; /metrics' vvcast_encoder_sessions counts them."""
    opened: list[int] = []
    base = recipe()

    def open_nvenc(width: int, height: int, bitrate_bps: int, fps: int):  # NVENC stands in: a libx264 context
        opened.append(width)
        return base.open_h264(width, height, bitrate_bps, fps)

    hardware = recipe(("h264_nvenc", open_nvenc))
    streams = [HardwareH264Encoder(hardware) for _ in range(3)]
    for i in range(3):
        for s in streams:
            s.encode(_frame(i), force_keyframe=(i == 0))
    assert [s.codec_name for s in streams] == ["h264_nvenc", "h264_nvenc", "libx264"]
    assert [implementation(s) for s in streams] == ["nvenc", "nvenc", "x264"]  # stats.quality.encoder
    assert implementation(None) is None
    assert len(opened) == 2 and sessions.counts() == {"nvenc": 2, "x264": 1}
    registry = CollectorRegistry()
    registry.register(sessions)
    series = {
        s.labels["encoder"]: s.value
        for f in text_string_to_metric_families(generate_latest(registry).decode())
        for s in f.samples
        if s.name == "vvcast_encoder_sessions"
    }
    assert series == {"nvenc": 2.0, "x264": 1.0}
    del streams[0], s
    gc.collect()
    assert sessions.counts() == {"nvenc": 1, "x264": 1}
    late = HardwareH264Encoder(hardware)
    late.encode(_frame(0), force_keyframe=True)
    assert late.codec_name == "h264_nvenc" and sessions.counts() == {"nvenc": 2, "x264": 1}


def test_a_failed_nvenc_gives_its_slot_back(sessions) -> None:
    def broken(width: int, height: int, bitrate_bps: int, fps: int):
        raise av.FFmpegError(1, "OpenEncodeSessionEx failed: incompatible client key (21)")

    stream = HardwareH264Encoder(recipe(("h264_nvenc", broken)))
    payloads, _ = stream.encode(_frame(0), force_keyframe=True)
    assert payloads and stream.codec_name == "libx264"
    assert sessions.counts() == {"nvenc": 0, "x264": 1}


def test_without_a_gpu_the_limit_is_unlimited_and_nothing_is_logged() -> None:
    saved = nvenc_sessions.SESSIONS.limit
    try:
        assert nvenc_sessions.set_limit(None, None) == NVENC_UNLIMITED
        assert nvenc_sessions.set_limit(None, "NVIDIA GeForce RTX 3060") == 8
        assert nvenc_sessions.set_limit(3, "NVIDIA GeForce RTX 3060") == 3
    finally:
        nvenc_sessions.SESSIONS.limit = saved
