"""Import speed of ``vvcast assets import`` (targets: >= 8 frames/s on 2 cores for 300 frames of 100k-
triangle meshes with 2048 x 2048 textures, and for 300 frames of 500k-point clouds).

    .venv/bin/python -m benchmarks.bench_import [--frames 300] [--kinds ply obj points] [--texture jpg|png]
                                                [--work DIR] [--keep]

Generates the sources first (the demo figure subdivided to 92k triangles, 2048 x 2048 atlases with photo-like
grain, or 500k points sampled from its surface; assets/export.py; not timed), then times the import of each
kind with the default options (atlas 1024 x 1024, Draco level 1) and prints one table: frames/s, per-frame
sizes, bitrate at 30 fps, and the machine's load average (the box is shared: numbers move with it).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from PIL import Image

TEXTURE_PX = 2048


def _write_frame(job: tuple[str, Path, int, str, int]) -> int:
    kind, out, index, texture, points = job
    from assets.export import demo_frames, sample_points, to_right_handed, write_obj, write_ply

    fr = demo_frames(1, subdivide=1 if kind != "points" else 0, texture_px=TEXTURE_PX, grain=True, start=index)[0]
    name = out / f"frame_{index:04d}"
    pos, faces = to_right_handed(fr.mesh)
    if kind == "points":
        pts, col = sample_points(fr.mesh, fr.texture, points, seed=index)
        write_ply(name.with_suffix(".ply"), pts * np.array([1, 1, -1], np.float32), colours=col)
        return points
    image = name.with_suffix("." + texture)
    if texture == "jpg":
        Image.fromarray(fr.texture).save(image, quality=90)
    else:
        Image.fromarray(fr.texture).save(image, compress_level=1)
    if kind == "obj":
        write_obj(name.with_suffix(".obj"), fr.mesh, fr.texture)
        name.with_suffix(".png").unlink()
        mtl = name.with_suffix(".mtl")
        mtl.write_text(mtl.read_text().replace(".png", "." + texture))
        if texture == "png":
            Image.fromarray(fr.texture).save(image, compress_level=1)
    else:
        write_ply(name.with_suffix(".ply"), pos, faces, uv=fr.mesh.uv, texture_file=image.name)
    return len(faces)


def generate(kind: str, out: Path, frames: int, texture: str, points: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(kind, out, i, texture, points) for i in range(frames)]
    with ProcessPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(_write_frame, jobs, chunksize=4))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--kinds", nargs="+", default=["ply", "obj", "points"], choices=["ply", "obj", "points"])
    ap.add_argument("--texture", choices=["jpg", "png"], default="jpg")
    ap.add_argument("--points", type=int, default=500_000)
    ap.add_argument("--work", type=Path, default=None, help="where to write the sources (default: a temp dir)")
    ap.add_argument("--keep", action="store_true", help="keep the sources and imports")
    args = ap.parse_args()
    from server.asset.importer import ImportOptions, import_sequence

    work = args.work or Path(tempfile.mkdtemp(prefix="vvcast-bench-import-"))
    rows = []
    try:
        for kind in args.kinds:
            src = work / f"src-{kind}-{args.frames}"
            if not src.is_dir() or len(list(src.glob(f"*.{'ply' if kind != 'obj' else 'obj'}"))) != args.frames:
                t0 = time.perf_counter()
                shutil.rmtree(src, ignore_errors=True)
                generate(kind, src, args.frames, args.texture, args.points)
                print(f"generated {args.frames} {kind} frames in {time.perf_counter() - t0:.0f} s", flush=True)
            load0 = os.getloadavg()[0]
            c0 = time.process_time()
            s = import_sequence(src, work / f"out-{kind}", ImportOptions(force=True))
            rows.append((kind, s, os.getloadavg()[0], load0, time.process_time() - c0))
            src_bytes = sum(p.stat().st_size for p in src.iterdir()) / args.frames
            rows[-1] = (*rows[-1], src_bytes)
    finally:
        if not args.keep and args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f"\nmachine: {os.cpu_count()} CPUs; {args.frames} frames per kind; textures {TEXTURE_PX}^2 {args.texture}")
    head = f"{'kind':7} {'per frame':>16} {'import s':>9} {'frames/s':>9} {'CPU ms/frame':>13} {'out kB/frame':>13}"
    head += f" {'Mbit/s@30':>10}"
    print(head + f" {'src MB/frame':>13} {'load avg':>9}")
    for kind, s, load1, load0, _cpu, src_bytes in rows:
        what = f"{s.elements[1]:,} pts" if s.kind == "point cloud" else f"{s.triangles[1]:,} tris"
        print(
            f"{kind:7} {what:>16} {s.seconds:9.1f} {s.frames_per_s:9.1f} {s.cpu_ms_per_frame:13.0f} "
            f"{s.bytes_per_frame / 1e3:13.1f} "
            f"{s.bitrate_mbps:10.1f} {src_bytes / 1e6:13.2f} {load0:4.1f}-{load1:.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
