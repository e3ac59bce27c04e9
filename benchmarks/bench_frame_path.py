"""The render thread's frame path on this machine's GL, per frame, as a session runs it: render at a recorded head
pose, hand the encoder a video frame, and the encoder thread's conversion to YUV 4:2:0, for the ways the server has
had of doing it, interleaved frame by frame (each first, second and third in turn) so that the box's load falls on
all of them alike:

- ``rgb copy``: read RGB, copy it into a PyAV frame (``from_ndarray``), swscale rgb24 -> yuv420p;
- ``rgba``: read RGBA straight into the PyAV frame's rows, swscale rgba -> yuv420p;
- ``rgba + levels``: as ``rgba``, drawing the mesh levels of detail (server/render/mesh_lod.py) within 1 px.

The poses are a HoloLens recording's (``--trace``), one per frame at the stream's rate, the volumetric demo playing
at its own. Columns: median wall and median CPU ms of this process per frame (render + hand-off; the conversion,
which runs on the encoder's thread, apart), and the interpreter lock's hold: a thread that asks for it every
millisecond reports how late it got it (p99, ms), the stall an event loop beside the render thread would see.

    .venv/bin/python -m benchmarks.bench_frame_path [--frames 300] [--trace 1]      # repo root
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
TRACES = REPO.parent / "shared" / "traces" / "hololens"
VARIANTS = ("rgb copy", "rgba", "rgba + levels")


class LockLatency:
    """A thread that sleeps 1 ms at a time and records how much later than asked it ran again (ms)."""

    def __init__(self) -> None:
        self.late_ms: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.perf_counter()
            time.sleep(0.001)
            self.late_ms.append((time.perf_counter() - t0 - 0.001) * 1e3)

    def __enter__(self) -> LockLatency:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _conditions():
    from server.protocol import frametag
    from server.render.content_box import ViewportRequest
    from server.render.view import View

    quest3_full = View.stereo(4128, 2208, vfov_deg=96.0)
    # the content boxes of a Quest-3-class request at the quality controller's smallest scale, 0.125 (what the
    # live stream settles at on this box): a pixel budget of 0.125^2 of both full eyes, in a 512x272 frame
    boxes = ViewportRequest(
        (512, 272), 1.0, 2.0, frametag.block_side_px(272), pixel_budget=0.125**2 * quest3_full.width * 2208
    )
    return (
        ("640x480 mono", View.mono(640, 480), None),
        ("784x256 stereo", View.stereo(784, 256, vfov_deg=29.0), None),
        ("Quest 3 boxes 512x272", quest3_full, boxes),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=300, help="frames per condition and way (default 300)")
    parser.add_argument("--trace", default="1", help="HoloLens trace number in ../shared (default 1)")
    parser.add_argument("--backend", default="auto", choices=("auto", "egl", "osmesa"))
    args = parser.parse_args(argv)

    import av

    import assets
    from predictor.pose import Pose
    from predictor.traces.loader import load_trace
    from server.asset import load
    from server.render.frame_cache import DecodedFrameCache
    from server.render.mesh_levels_pool import MeshLevelsPool
    from server.render.renderer import Renderer

    trace = load_trace(TRACES / f"{args.trace}.csv")
    video = load(assets.default_asset_path())
    pool = MeshLevelsPool(video)
    pool.start()
    deadline = time.monotonic() + 300.0
    while pool.built < video.frame_count and time.monotonic() < deadline:
        time.sleep(0.1)
    if pool.built < video.frame_count:
        raise SystemExit(f"the demo's mesh levels were not built within 300 s ({pool.built} of {video.frame_count})")
    cache = DecodedFrameCache(video.frame_count, 512_000_000)
    renderers = {
        "rgb copy": Renderer(video, backend=args.backend, frame_cache=cache),
        "rgba": Renderer(video, backend=args.backend, frame_cache=cache),
        "rgba + levels": Renderer(video, backend=args.backend, frame_cache=cache, mesh_levels=pool),
    }
    gl_renderer = renderers["rgba"].gl_renderer
    print(f"GL: {gl_renderer}; trace {trace.name}; {args.frames} frames per condition and way; levels: {pool.source}")
    print(f"{'condition':24s} {'way':14s} {'wall ms':>8s} {'CPU ms':>7s} {'to yuv ms':>9s} {'lock p99 ms':>11s} levels")
    try:
        for name, view, request in _conditions():
            results: dict[str, dict[str, list[float]]] = {v: {"wall": [], "cpu": [], "yuv": []} for v in VARIANTS}
            levels_seen: dict[str, set[int]] = {v: set() for v in VARIANTS}
            lock: dict[str, list[float]] = {v: [] for v in VARIANTS}
            for k in range(args.frames + 10):
                i = (k * 2) % len(trace.t_s)  # 30 fps along a 60 Hz recording
                pose = Pose(float(trace.t_s[i]), trace.position_m[i], trace.orientation_xyzw[i])
                t_s = k / 30.0
                for way in VARIANTS[k % 3 :] + VARIANTS[: k % 3]:  # each way first, second and third in turn
                    r = renderers[way]
                    extra = {} if request is None else {"viewport": request}
                    with LockLatency() as latency:
                        c0, w0 = time.process_time(), time.perf_counter()
                        if way == "rgb copy":
                            rgb = r.render(pose, view, t_s=t_s, frame_number=k, **extra)
                            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
                        else:
                            w, h = r.output_size(view, None, request)
                            frame = av.VideoFrame(w, h, "rgba")
                            plane = frame.planes[0]
                            rows = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
                            r.render_rgba(rows, pose, view, t_s=t_s, frame_number=k, **extra)
                        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
                    y0 = time.perf_counter()
                    frame.reformat(format="yuv420p")
                    yuv = time.perf_counter() - y0
                    if k >= 10:
                        results[way]["wall"].append(wall * 1e3)
                        results[way]["cpu"].append(cpu * 1e3)
                        results[way]["yuv"].append(yuv * 1e3)
                        lock[way].extend(latency.late_ms)
                        levels_seen[way].update(r.last_mesh_levels)
            for way in VARIANTS:
                res = results[way]
                print(
                    f"{name:24s} {way:14s} {np.median(res['wall']):8.2f} {np.median(res['cpu']):7.2f} "
                    f"{np.median(res['yuv']):9.2f} {np.percentile(lock[way], 99):11.2f} "
                    f"{sorted(levels_seen[way])}"
                )
    finally:
        for r in renderers.values():
            r.close()
        pool.close()


if __name__ == "__main__":
    main()
