"""The box's NVIDIA GPUs and what each worker is given: a GPU (round robin), its share of that GPU's NVENC
sessions, and its share of the cores for llvmpipe's render threads. Finding the GPUs reads ``nvidia-smi`` when it
exists, else ``/proc/driver/nvidia/gpus``; everything after that is a pure function of the list found, so the
rules are tested with made-up lists on a box without a GPU (where nothing changes: no GPU, no GPU variables)."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from server.config.values import NVENC_UNLIMITED as UNLIMITED  # --nvenc-sessions unlimited
from server.rtc.nvenc_sessions import default_nvenc_sessions
from server.stream.hwaccel import proc_gpu_models, query_nvidia_smi

LOG = logging.getLogger("vvcast.box")

#: the variable that tells a worker which GPU (nvidia-smi's index) to render on (server/render/backend.py)
GPU_ENV = "VVCAST_GPU_INDEX"


@dataclass(frozen=True)
class Gpu:
    """One NVIDIA GPU as ``nvidia-smi`` numbers it: its index, name and UUID (UUID None when not known)."""

    index: int
    name: str
    uuid: str | None = None


def parse_nvidia_smi(text: str) -> list[Gpu]:
    """The GPUs in ``nvidia-smi --query-gpu=index,name,uuid --format=csv,noheader`` output (lines that do not
    parse are skipped)."""
    gpus = []
    for line in text.splitlines():
        parts = [p.strip() for p in line.split(",")]
        if len(parts) >= 2 and parts[0].isdigit():
            gpus.append(Gpu(int(parts[0]), parts[1], parts[2] if len(parts) > 2 and parts[2] else None))
    return gpus


def find_gpus(nvidia_smi: str | None = "nvidia-smi", proc: Path = Path("/proc"), timeout_s: float = 10.0) -> list[Gpu]:
    """This box's NVIDIA GPUs: from ``nvidia-smi`` when it is on the PATH and answers, else one per
    ``/proc/driver/nvidia/gpus/*/information`` (name from its Model line, numbered in bus order), else none."""
    text = query_nvidia_smi("index,name,uuid", nvidia_smi, timeout_s)
    if text is not None and (gpus := parse_nvidia_smi(text)):
        return gpus
    return [Gpu(i, model or "NVIDIA GPU") for i, model in enumerate(proc_gpu_models(proc))]


def assign_gpus(gpus: Sequence[Gpu], workers: int) -> list[Gpu | None]:
    """Each worker's GPU, round robin over ``gpus`` (worker i gets gpus[i % len]); all None without GPUs."""
    return [gpus[i % len(gpus)] if gpus else None for i in range(workers)]


def nvenc_shares(assigned: Sequence[Gpu | None], per_gpu: int | None) -> list[int | None]:
    """Each worker's NVENC sessions: its GPU's limit (``per_gpu``, or from its name when None) split across the
    workers on that GPU as even as whole numbers go (the first ones one more), so the box never opens more than
    the GPU allows; None for a worker without a GPU (it has no NVENC) and UNLIMITED stays UNLIMITED."""
    shares: list[int | None] = []
    for i, gpu in enumerate(assigned):
        if gpu is None:
            shares.append(None)
            continue
        limit = default_nvenc_sessions(gpu.name) if per_gpu is None else per_gpu
        if limit >= UNLIMITED:
            shares.append(UNLIMITED)
            continue
        mates = [j for j, g in enumerate(assigned) if g is not None and g.index == gpu.index]
        base, extra = divmod(limit, len(mates))
        shares.append(base + (1 if mates.index(i) < extra else 0))
    return shares


def render_threads(cores: int, workers: int) -> int:
    """llvmpipe threads per worker: the cores split across the workers, at least 1."""
    return max(1, cores // max(1, workers))


def worker_env(gpu: Gpu | None, workers: int, cores: int, environ: Mapping[str, str]) -> dict[str, str]:
    """The variables a worker is started with on top of the front's: with a GPU, which one (GPU_ENV for EGL,
    CUDA_VISIBLE_DEVICES for NVENC through CUDA) unless the user set CUDA_VISIBLE_DEVICES or EGL_DEVICE_ID
    themselves; LP_NUM_THREADS (llvmpipe's render threads, CPU rendering only) unless the user set it."""
    env: dict[str, str] = {}
    if gpu is not None and "CUDA_VISIBLE_DEVICES" not in environ and "EGL_DEVICE_ID" not in environ:
        env[GPU_ENV] = str(gpu.index)
        env["CUDA_VISIBLE_DEVICES"] = gpu.uuid or str(gpu.index)
    if "LP_NUM_THREADS" not in environ:
        env["LP_NUM_THREADS"] = str(render_threads(cores, workers))
    return env
