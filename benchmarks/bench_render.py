"""Render benchmark: median ms per frame of render + read back, per backend, plus volumetric playback costs.

    .venv/bin/python -m benchmarks.bench_render [--frames 60] [--backends egl osmesa] [--no-pyrender]    # repo root

Each backend runs in its own process (``-m benchmarks.bench_render --child``: PYOPENGL_PLATFORM is read once at
import). Rows:
- static demo mesh (figure.drc, 23k triangles): render + read back, 640x480 and 1280x720, mono and stereo;
- volumetric demo (wave.json): a whole new frame per call (mesh decode + texture decode + upload + render +
  read back), called back to back and paced at the video's 30 fps (decode of the next frame overlaps);
- the volumetric frame's parts measured one after another on one thread (no overlap);
- pyrender's OffscreenRenderer as shipped (default flags, and RenderFlags.FLAT) on the same mesh, for reference.
Columns: median wall-clock ms per frame, and median CPU ms per frame of the whole process (all threads, so
llvmpipe's rasteriser threads and the decode worker count): on a machine shared with other jobs the CPU time
is the steadier measure of the work a frame takes; wall time is what a session sees.
Targets (on a 2-core CPU): <= 12 ms at 640x480, <= 25 ms at 1280x720, whole volumetric frame <= 20 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def _median_ms(samples: list[float]) -> float:
    return float(np.median(samples) * 1000.0)


def _time(fn, n: int, warmup: int = 5) -> tuple[float, float]:
    """(median wall ms, median CPU ms of this process, all threads) per call."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return _median_ms(wall), _median_ms(cpu)


def child(backend: str, frames: int, with_pyrender: bool) -> list[dict]:
    import assets
    from predictor.pose import Pose
    from server.render.renderer import Renderer
    from server.render.view import View

    rows: list[dict] = []
    head = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])
    sizes = ((640, 480), (1280, 720))
    with Renderer(assets.static_asset_path("drc"), backend=backend) as r:
        gl_renderer = r.gl_renderer
        for w, h in sizes:
            for kind, view in (("mono", View.mono(w, h)), ("stereo", View.stereo(w, h))):
                ms, cpu = _time(lambda v=view: r.render(head, v, frame_number=1), frames)
                rows.append({"what": f"static mesh {kind}", "size": f"{w}x{h}", "ms": ms, "cpu": cpu})
    with Renderer(assets.default_asset_path(), backend=backend) as r:
        video = r.asset
        for w, h in sizes:
            view = View.mono(w, h)
            i = 0

            def step(v=view) -> None:
                nonlocal i
                i += 1
                r.render(head, v, t_s=i / video.fps, frame_number=i)

            ms, cpu = _time(step, frames)
            rows.append({"what": "volumetric frame, back to back", "size": f"{w}x{h}", "ms": ms, "cpu": cpu})
            paced = []
            period = 1.0 / video.fps
            next_t = time.perf_counter()
            for _ in range(frames):
                next_t += period
                time.sleep(max(0.0, next_t - time.perf_counter()))
                t0 = time.perf_counter()
                step()
                paced.append(time.perf_counter() - t0)
            rows.append({"what": "volumetric frame, paced 30 fps", "size": f"{w}x{h}", "ms": _median_ms(paced)})
        # the parts, sequentially on this thread
        from OpenGL import GL

        reader = video.reader()
        idx = iter(range(10**9))
        mesh_ms, mesh_cpu = _time(lambda: reader.mesh(next(idx) % video.frame_count), frames)
        tex_idx = iter(range(10**9))
        tex_ms, tex_cpu = _time(lambda: reader._texture(next(tex_idx) % video.frame_count), frames)
        frame = reader.frame(3)
        reader.close()
        r._platform.make_current()

        def upload() -> None:
            r._mesh.set_mesh(frame.mesh)
            r._mesh.set_texture(frame.texture)
            GL.glFinish()

        up_ms, up_cpu = _time(upload, frames)
        r._shown_index = None
        rows += [
            {"what": "  part: Draco mesh decode", "size": "23k tris", "ms": mesh_ms, "cpu": mesh_cpu},
            {"what": "  part: H.264 atlas decode + RGB", "size": "512x512", "ms": tex_ms, "cpu": tex_cpu},
            {"what": "  part: upload mesh + texture", "size": "in place", "ms": up_ms, "cpu": up_cpu},
        ]
    if with_pyrender:
        rows += _pyrender_rows(backend, frames)
    for row in rows:
        row["backend"] = backend
        row["gl"] = gl_renderer
    return rows


def _pyrender_rows(backend: str, frames: int) -> list[dict]:
    import pyrender
    import trimesh
    from PIL import Image

    import assets
    from predictor.pose import Pose
    from server.asset import load
    from server.render.camera import camera_to_world_gl

    a = load(assets.static_asset_path("drc"))
    world = (a.mesh.positions_m + assets.DEMO_ANCHOR_M) * np.array([1.0, 1.0, -1.0])
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(a.texture))
    visual = trimesh.visual.TextureVisuals(uv=a.mesh.uv, material=material)
    scene = pyrender.Scene(bg_color=[0, 0, 0, 1.0], ambient_light=[0.3, 0.3, 0.3])
    tm = trimesh.Trimesh(world, a.mesh.faces[:, ::-1], visual=visual, process=False)
    scene.add(pyrender.Mesh.from_trimesh(tm))
    head = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])
    scene.add(pyrender.PerspectiveCamera(yfov=np.radians(60), aspectRatio=4 / 3), pose=camera_to_world_gl(head))
    scene.add(pyrender.DirectionalLight(intensity=3.0), pose=camera_to_world_gl(head))
    rows = []
    osr = pyrender.OffscreenRenderer(640, 480)
    cases = (("pyrender as shipped (PBR)", pyrender.RenderFlags.NONE), ("pyrender FLAT", pyrender.RenderFlags.FLAT))
    for name, flags in cases:
        ms, cpu = _time(lambda f=flags: osr.render(scene, flags=f), max(10, frames // 3), warmup=3)
        rows.append({"what": name, "size": "640x480", "ms": ms, "cpu": cpu})
    osr.delete()
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--backends", nargs="+", default=["egl", "osmesa"], choices=["egl", "osmesa"])
    ap.add_argument("--no-pyrender", action="store_true", help="skip the pyrender reference rows")
    ap.add_argument("--child", choices=["egl", "osmesa"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.frames, not args.no_pyrender)))
        return 0
    rows: list[dict] = []
    for backend in args.backends:
        env = dict(os.environ)
        env.pop("PYOPENGL_PLATFORM", None)
        cmd = [sys.executable, "-m", "benchmarks.bench_render", "--child", backend, "--frames", str(args.frames)]
        if args.no_pyrender:
            cmd.append("--no-pyrender")
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
        if proc.returncode != 0:
            print(f"{backend}: failed\n{proc.stderr[-2000:]}", file=sys.stderr)
            continue
        rows += json.loads(proc.stdout.strip().splitlines()[-1])
    if not rows:
        return 1
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"machine: {os.cpu_count()} CPUs, load average {load}; GL: {rows[0]['gl']}; medians of {args.frames} frames")
    print(f"{'backend':8} {'what':36} {'size':10} {'wall ms':>8} {'CPU ms':>7}")
    for row in rows:
        cpu = f"{row['cpu']:7.1f}" if "cpu" in row else f"{'':7}"
        print(f"{row['backend']:8} {row['what']:36} {row['size']:10} {row['ms']:8.1f} {cpu}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
