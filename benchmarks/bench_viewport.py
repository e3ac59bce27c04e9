"""Content viewport and depth grid benchmark: per frame, the whole-eye stereo render against the content
viewport's at the same pixel budget and at the eyes' density, and the depth grid's cost (read back, nearest per
cell, zlib + base64) and the part of it left on the render thread (the read-back; the render worker reduces and
encodes on a thread of its own), on the demo's volumetric figure seen from the default head.

    .venv/bin/python -m benchmarks.bench_viewport [--frames 60] [--backend auto] [--size 776x414]    # repo root

``--size`` is the stream's frame (both eyes side by side, at the stream's scale); the eyes' full resolution is
``--full`` (default a Quest 3 class 2 x 2064 x 2208). Columns: median wall ms and median process CPU ms per frame,
the pixels drawn and the boxes' density (video pixels per full-resolution eye pixel).
"""

from __future__ import annotations

import argparse

from benchmarks.bench_render import _time


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT") from None
    if w < 32 or h < 32 or w % 4 or h % 2:
        raise argparse.ArgumentTypeError(f"{text}: need width a multiple of 4 and height even, both >= 32")
    return w, h


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--backend", default="auto", choices=("auto", "egl", "osmesa"))
    parser.add_argument("--size", type=_size, default=(776, 414))
    parser.add_argument("--full", type=_size, default=(4128, 2208))
    args = parser.parse_args(argv)

    import assets
    from predictor.pose import Pose
    from server.protocol import frametag
    from server.render.content_box import ViewportRequest
    from server.render.renderer import Renderer
    from server.render.view import View

    head = Pose(0.0, assets.DEFAULT_HEAD_M, [0, 0, 0, 1])
    (w, h), (fw, fh) = args.size, args.full
    scaled, full = View.stereo(w, h, vfov_deg=96.0), View.stereo(fw, fh, vfov_deg=96.0)
    top = frametag.block_side_px(h)
    budget = ViewportRequest((w, h), 1.0, 3.0, top, pixel_budget=float(w * h))
    dense = ViewportRequest((w, h), 1.0, 3.0, top)
    rows = []
    with Renderer(assets.default_asset_path(), backend=args.backend) as r:
        ms, cpu = _time(lambda: r.render(head, scaled, t_s=0.0, frame_number=1), args.frames)
        rows.append(("whole eyes", ms, cpu, w * h, w / fw))
        for name, request in (("viewport, same pixel budget", budget), ("viewport, fit to the frame", dense)):
            ms, cpu = _time(lambda q=request: r.render(head, full, t_s=0.0, frame_number=1, viewport=q), args.frames)
            plan = r.last_viewport
            assert plan is not None
            drawn = sum(b.video.w * b.video.h for b in plan.boxes)
            rows.append((name, ms, cpu, drawn, plan.density))
        ms, cpu = _time(lambda: r.depth_grids(32, 32).message(), args.frames)
        rows.append(("depth grid 32x32 (after the last row)", ms, cpu, 0, 0.0))
        ms, cpu = _time(r.read_depth, args.frames)
        rows.append(("  of which the read-back (render thread)", ms, cpu, 0, 0.0))
        gl = r.gl_renderer
    print(f"content viewport, {args.backend} ({gl}), stream {w}x{h}, eyes {fw}x{fh}, {args.frames} frames")
    print(f"{'what':40s} {'ms':>7s} {'cpu ms':>7s} {'pixels':>8s} {'density':>8s}")
    for name, ms, cpu, px, d in rows:
        print(f"{name:40s} {ms:7.2f} {cpu:7.2f} {px:8d} {d:8.3f}")


if __name__ == "__main__":
    main()
