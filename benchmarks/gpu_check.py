"""GPU check for an NVIDIA machine: render the demo asset with NVIDIA's EGL and encode it with NVENC.

One short, prepared run (about a minute). It uses the product's own parts: server.stream.hwaccel picks the hardware,
server.render.Renderer renders the demo asset (PYOPENGL_PLATFORM=egl, so libglvnd dispatches to NVIDIA's EGL),
and aiortc's H.264 path (configured by server.stream.hwaccel.configure_encoders) encodes with h264_nvenc. libx264 on
the same frames is the baseline. The colour conversion is timed both ways: swscale on the CPU, and the renderer's
GPU pass that reads YUV 4:2:0 straight into the encoder's frame (server/render/yuv_pass.py). It prints a table of
medians and exits 1 unless the GPU path was really used (GL_RENDERER names NVIDIA and NVENC encoded every frame),
so a silent fallback to the CPU cannot pass.

    .venv/bin/python -m benchmarks.gpu_check                 # on the host, from the repository root
    docker compose -f compose.yaml -f compose.gpu.yaml run --rm vvcast python3 /app/benchmarks/gpu_check.py
    .venv/bin/python -m benchmarks.gpu_check --allow-cpu     # same measurement on a CPU box, for comparison
    .venv/bin/python -m benchmarks.gpu_check --headset quest3     # a headset-class request
    .venv/bin/python -m benchmarks.gpu_check --headset all        # each headset class in turn
    .venv/bin/python -m benchmarks.gpu_check --sessions-per-gpu   # sessions per GPU, --processes auto

Headset classes (two eyes side by side at the display's rate): ``quest3`` 2 x 2064x2208 @ 72, ``hololens2`` 2 x
1440x936 @ 60, ``pico4`` 2 x 2160x2160 @ 90. To check on the first GPU run: NVENC's H.264 encoder is commonly
limited to 4096 pixels a side, and the Quest 3 and Pico 4 frames are 4128 and 4320 wide (then the server must start
those sessions at a scale under that width, or encode HEVC). Not run yet: no GPU was lent so far.

(In the image the project is installed, so the file runs on its own: it imports nothing from benchmarks/.)

Written from the NVIDIA/FFmpeg/glvnd documentation; see docs/docker.md for whether it has been run.
"""

from __future__ import annotations

import argparse
import fractions
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

#: headset-class requests: the side-by-side frame (two eyes) and the display rate
HEADSETS: dict[str, tuple[int, int, float]] = {
    "hololens2": (2 * 1440, 936, 60.0),
    "quest3": (2 * 2064, 2208, 72.0),
    "pico4": (2 * 2160, 2160, 90.0),
}


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def _poses(n: int, fps: float):
    """A head sweeping +-20 deg yaw and bobbing 5 cm in front of the demo figure (Unity frame, xyzw)."""
    import numpy as np

    from predictor.pose import Pose

    out = []
    for i in range(n):
        t = i / fps
        yaw = np.radians(20.0) * np.sin(2 * np.pi * 0.25 * t)
        out.append(
            Pose(t, [0.0, 1.6 + 0.05 * np.sin(2 * np.pi * 0.5 * t), 0.0], [0.0, np.sin(yaw / 2), 0.0, np.cos(yaw / 2)])
        )
    return out


def _encode_all(encoder, frames, fps: float) -> tuple[list[float], int]:
    """Encode ``frames`` (av.VideoFrame yuv420p) through an aiortc encoder: per-frame ms, total bytes."""
    times_ms, total = [], 0
    for i, frame in enumerate(frames):
        frame.pts, frame.time_base = i, fractions.Fraction(1, int(fps))
        t0 = time.perf_counter()
        payloads, _ = encoder.encode(frame, force_keyframe=(i == 0))
        times_ms.append((time.perf_counter() - t0) * 1e3)
        total += sum(len(p) for p in payloads)
    return times_ms, total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=240, help="frames to render and encode (240)")
    parser.add_argument("--width", type=int, default=2560, help="stereo frame width px (2560: 2 x 1280)")
    parser.add_argument("--height", type=int, default=1440, help="frame height px (1440)")
    parser.add_argument("--fps", type=float, default=60.0, help="frame rate the encoders are set up for")
    parser.add_argument("--allow-cpu", action="store_true", help="measure even without the GPU path")
    parser.add_argument(
        "--headset",
        choices=[*HEADSETS, "all"],
        default=None,
        help="a headset-class request instead of --width/--height/--fps ('all': each in turn, in fresh processes)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers as JSON here")
    parser.add_argument(
        "--sessions-per-gpu",
        action="store_true",
        help="instead: sessions per GPU with --processes auto (benchmarks/sessions_per_gpu.py; the rest of the "
        "arguments go to it)",
    )
    args, rest = parser.parse_known_args()
    if args.sessions_per_gpu:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from sessions_per_gpu import main as sessions_per_gpu

        return sessions_per_gpu(rest)
    if rest:
        parser.error("unrecognized arguments: " + " ".join(rest))
    if args.headset == "all":
        import subprocess

        rest = [a for a in sys.argv[1:] if a not in ("--headset", "all")]
        codes = [
            subprocess.call([sys.executable, "-m", "benchmarks.gpu_check", "--headset", name, *rest])
            for name in HEADSETS
        ]
        return max(codes)
    if args.headset is not None:
        args.width, args.height, args.fps = HEADSETS[args.headset]
        print(f"headset class {args.headset}: {args.width}x{args.height} (two eyes) @ {args.fps:g}")

    from server.stream import hwaccel

    info = hwaccel.detect_hardware()
    print(f"machine: {platform.node()} ({os.cpu_count()} CPUs)")
    for reason in info.reasons:
        print(f"  {reason}")
    gpu_path = (info.render_backend, info.egl_vendor, info.h264_encoder) == ("egl", "nvidia", "h264_nvenc")
    if not gpu_path and not args.allow_cpu:
        print(
            "gpu_check: FAIL: this machine does not get the NVIDIA path (see the lines above); "
            "--allow-cpu measures anyway",
            file=sys.stderr,
        )
        return 1

    # --- render: the product's Renderer on the chosen backend (EGL -> NVIDIA through libglvnd)
    import av
    import numpy as np

    from server.asset.default import default_asset_path
    from server.render.renderer import Renderer
    from server.render.view import View

    view = View.stereo(args.width, args.height)
    renderer = Renderer(asset=default_asset_path(), backend=info.render_backend, tag=True, yuv_on_gpu=True)
    print(f"render: {renderer.backend_name}, GL_RENDERER {renderer.gl_renderer!r}, {renderer.gl_version}")
    poses = _poses(args.frames, args.fps)
    render_ms, draw_ms, read_ms, frames, brightness = [], [], [], [], []
    swscale_ms: list[float] = []
    gpu_yuv_ms: list[float] = []
    try:
        for i, pose in enumerate(poses):
            t0 = time.perf_counter()
            rgb = renderer.render(pose, view, t_s=pose.t_s, frame_number=i)
            render_ms.append((time.perf_counter() - t0) * 1e3)
            draw_ms.append(renderer.last_timings_s["draw"] * 1e3)
            read_ms.append(renderer.last_timings_s["read"] * 1e3)
            brightness.append(float(rgb.mean()))
            t1 = time.perf_counter()
            frames.append(av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p"))
            swscale_ms.append((time.perf_counter() - t1) * 1e3)
        # the same frames with the colour conversion on the GPU (server/render/yuv_pass.py), read into the planes
        # of the encoder's frames: what a session does when the GL renderer is a hardware GPU
        for i, pose in enumerate(poses):
            t0 = time.perf_counter()
            out = av.VideoFrame(args.width, args.height, "yuv420p")
            planes = tuple(np.frombuffer(p, np.uint8).reshape(p.height, p.line_size) for p in out.planes)
            renderer.render_yuv420(planes, pose, view, t_s=pose.t_s, frame_number=i)
            gpu_yuv_ms.append((time.perf_counter() - t0) * 1e3)
    finally:
        renderer.close()
    lit = statistics.median(brightness)

    # --- encode: aiortc's H.264 path, NVENC as configured, libx264 as the baseline
    import aiortc.codecs
    import aiortc.rtcrtpsender
    from aiortc.rtcrtpparameters import RTCRtpCodecParameters

    h264 = RTCRtpCodecParameters(mimeType="video/H264", clockRate=90000, payloadType=97)
    results: dict[str, dict[str, float | str]] = {}
    for name in dict.fromkeys([info.h264_encoder, "libx264"]):
        hwaccel.configure_encoders(hwaccel.HardwareInfo(info.gpu, info.render_backend, info.egl_vendor, name))
        encoder = aiortc.rtcrtpsender.get_encoder(h264)
        times, total = _encode_all(encoder, frames, args.fps)
        used = getattr(encoder, "codec_name", "libx264")
        results[name] = {
            "used": used,
            "p50_ms": statistics.median(times[1:]),
            "p95_ms": _percentile(times[1:], 0.95),
            "kbps": total * 8 / (len(frames) / args.fps) / 1e3,
        }
    aiortc.rtcrtpsender.get_encoder = aiortc.codecs.get_encoder

    rows = [
        ("render (frame + draw + read back)", statistics.median(render_ms), _percentile(render_ms, 0.95)),
        ("  draw", statistics.median(draw_ms), _percentile(draw_ms, 0.95)),
        ("  read back", statistics.median(read_ms), _percentile(read_ms, 0.95)),
        ("RGB -> yuv420p on the CPU (swscale)", statistics.median(swscale_ms), _percentile(swscale_ms, 0.95)),
        (
            "render + yuv420p on the GPU (yuv_pass, read into the planes)",
            statistics.median(gpu_yuv_ms),
            _percentile(gpu_yuv_ms, 0.95),
        ),
    ] + [
        (f"encode {name} (used: {r['used']}, {r['kbps']:.0f} kbit/s)", r["p50_ms"], r["p95_ms"])
        for name, r in results.items()
    ]
    print(f"\n{args.frames} frames, {args.width}x{args.height} stereo, {args.fps:g} fps; ms per frame")
    print(f"{'step':<58} {'median':>8} {'p95':>8}")
    for label, p50, p95 in rows:
        print(f"{label:<58} {p50:8.2f} {p95:8.2f}")
    print(f"median frame brightness {lit:.1f} of 255 (0 would mean nothing was drawn)")

    ok = True
    if gpu_path:
        if "nvidia" not in renderer.gl_renderer.lower():
            print(f"gpu_check: FAIL: GL_RENDERER {renderer.gl_renderer!r} is not NVIDIA", file=sys.stderr)
            ok = False
        if results["h264_nvenc"]["used"] != "h264_nvenc":
            print("gpu_check: FAIL: NVENC fell back to libx264 during the run", file=sys.stderr)
            ok = False
    if lit <= 1.0:
        print("gpu_check: FAIL: the rendered frames are black", file=sys.stderr)
        ok = False
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {"hardware": info.as_labels(), "gl_renderer": renderer.gl_renderer, "rows": rows, "encoders": results},
                indent=1,
            )
        )
    print("gpu_check: OK" if ok else "gpu_check: FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
