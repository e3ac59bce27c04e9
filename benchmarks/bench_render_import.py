"""Render and playback cost of imported captures (targets: <= 20 ms per 640x480 frame for 100k triangles
or 500k points, playing at 30 fps).

    .venv/bin/python -m benchmarks.bench_render_import [--backend egl|osmesa] [--frames 60] [--points 500000]

Imports (not timed) a 30-frame sequence of 500k-point clouds and one of 92k-triangle meshes with 1024 x 1024
atlases (the demo figure, assets/export.py), then times, at 640x480 mono with the head 1.5 m from the figure:
render + read back of a shown frame; a whole new frame per call (decode wait + upload + render), back to back and
paced at 30 fps (the next frame decodes meanwhile); for the point cloud also every point drawn (no level of
detail) and the decode of the levels drawn and of all of them. Medians; CPU ms is the whole process (all
threads), the steadier figure on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_render import _time as time_call


def _time(fn, n: int, warmup: int = 3) -> tuple[float, float]:
    """(median wall ms, median CPU ms) per call: bench_render's timer, with 3 warm-up calls."""
    return time_call(fn, n, warmup)


def _paced(fn, n: int, fps: float = 30.0) -> float:
    period, samples = 1.0 / fps, []
    next_t = time.perf_counter()
    for i in range(n):
        next_t += period
        t0 = time.perf_counter()
        fn(i)
        samples.append(time.perf_counter() - t0)
        time.sleep(max(0.0, next_t - time.perf_counter()))
    return float(np.median(samples) * 1e3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="egl", choices=["egl", "osmesa"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--points", type=int, default=500_000)
    args = ap.parse_args()
    from assets.export import demo_frames, export
    from predictor.pose import Pose
    from server.asset.importer import ImportOptions, import_sequence
    from server.render.renderer import Renderer
    from server.render.view import View

    work = Path(tempfile.mkdtemp(prefix="vvcast-bench-render-"))
    frames = demo_frames(30, subdivide=1, texture_px=1024, grain=True)
    export("ply", work / "src-mesh", frames)
    import_sequence(work / "src-mesh", work / "mesh", ImportOptions())
    export("points", work / "src-points", demo_frames(30), points=args.points)
    import_sequence(work / "src-points", work / "points", ImportOptions())
    pose = Pose(0.0, [0.0, 1.6, 0.5], [0, 0, 0, 1])
    view = View.mono(640, 480)
    rows = []
    with Renderer(work / "mesh", backend=args.backend) as r:
        gl = r.gl_renderer
        tris = len(r._prefetch.get(0).mesh.faces)  # noqa: SLF001
        r.render(pose, view, t_s=0.0)
        rows.append(
            (
                "mesh: render + read back (shown frame)",
                f"{tris:,} tris",
                *_time(lambda: r.render(pose, view, t_s=0.0), args.frames),
            )
        )
        step = iter(range(1, 10**6))
        rows.append(
            (
                "mesh: new frame, back to back",
                "1024^2 atlas",
                *_time(lambda: r.render(pose, view, t_s=next(step) / 30), args.frames),
            )
        )
        rows.append(
            (
                "mesh: new frame, paced 30 fps",
                "",
                _paced(lambda i: r.render(pose, view, t_s=i / 30), args.frames),
                float("nan"),
            )
        )
        reader = r.asset.reader()
        rows.append(("mesh:   part: Draco decode (level 1)", "", *_time(lambda: reader.mesh(3), 20)))
        rows.append(
            ("mesh:   part: atlas decode + RGB", "", *_time(lambda: reader._texture(reader._next), 20, warmup=0))
        )  # noqa: SLF001
        reader.close()
    for label, kw in (
        ("points: level of detail", {}),
        ("points: every point", {"max_points": None, "point_spacing_px": 0.01}),
    ):
        with Renderer(work / "points", backend=args.backend, **kw) as r:
            r.render(pose, view, t_s=0.0)
            n = r.last_points["points"]
            rows.append(
                (
                    f"{label}: render + read back",
                    f"{n:,} pts",
                    *_time(lambda: r.render(pose, view, t_s=0.0), args.frames),
                )
            )
            step = iter(range(1, 10**6))
            rows.append(
                (
                    f"{label}: new frame, back to back",
                    "",
                    *_time(lambda r=r, s=step: r.render(pose, view, t_s=next(s) / 30), args.frames),
                )
            )
            rows.append(
                (
                    f"{label}: new frame, paced 30 fps",
                    "",
                    _paced(lambda i: r.render(pose, view, t_s=i / 30), args.frames),
                    float("nan"),
                )
            )
            reader = r.asset.reader()
            levels = r.last_points["levels"]
            rows.append(
                (
                    f"{label}:   part: Draco decode",
                    f"{levels} levels",
                    *_time(lambda rd=reader, lv=levels: rd.frame(5, lv), 10),
                )
            )
            reader.close()
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"machine: {os.cpu_count()} CPUs, load average {load}; GL: {gl} ({args.backend})")
    print("640x480 mono, head 1.5 m from the figure; medians")
    print(f"{'what':52} {'size':>14} {'wall ms':>8} {'CPU ms':>7}")
    for what, size, ms, cpu in rows:
        print(f"{what:52} {size:>14} {ms:8.1f} {'' if np.isnan(cpu) else f'{cpu:7.1f}'}")
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
