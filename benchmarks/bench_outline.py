"""Content outline benchmark: how much of each eye the content box takes with the mesh's convex-hull outline
against its bounding box's corners, and what the hull costs, over the demo's volumetric frames.

    .venv/bin/python -m benchmarks.bench_outline [--step 6]    # repo root

For every ``--step``-th frame of the demo and each headset class's left eye (the fake headset's eyes: 60 deg
vertical field of view at the class's eye size), the head is put at a grid of poses about the default head (yaw
-20..20 deg, pitch -10..10 deg, 0.3 m left and right) and the content box (no margin) is projected from both
outlines. Columns: the box's area as a share of the eye (median), the hull box's area over the corners' box's
(median, min, max), the outline's points per frame (median) and the hull's wall ms per frame (median).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

#: (class, left eye's width, height in pixels), as the fake headset asks (headset/network_faults.py)
CLASSES = (("HoloLens 2", 1440, 936), ("Quest 3", 2064, 2208))


def _poses(head_m: np.ndarray):  # -> list[Pose]
    from scipy.spatial.transform import Rotation

    from predictor.pose import Pose

    poses = []
    for yaw in (-20.0, -10.0, 0.0, 10.0, 20.0):
        for pitch in (-10.0, 0.0, 10.0):
            for dx in (-0.3, 0.0, 0.3):
                q = Rotation.from_euler("yx", [yaw, pitch], degrees=True).as_quat()  # x, y, z, w
                poses.append(Pose(0.0, head_m + [dx, 0.0, 0.0], q))
    return poses


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--step", type=int, default=6, help="every STEP-th frame of the demo (default 6)")
    args = parser.parse_args(argv)
    if args.step < 1:
        parser.error(f"--step {args.step}: need 1 or more")

    import assets
    from server.asset import load
    from server.render.camera import CONTENT_ANCHOR_M
    from server.render.content_box import box_corners_m, content_box, mesh_bounds, mesh_outline
    from server.render.view import View

    video = load(assets.default_asset_path())
    reader = video.reader()
    frames = []
    hull_ms = []
    try:
        for index in range(0, video.frame_count, args.step):
            mesh = reader.frame(index).mesh
            t0 = time.perf_counter()
            outline = mesh_outline(mesh)
            hull_ms.append(1000.0 * (time.perf_counter() - t0))
            bounds = mesh_bounds(mesh)
            if outline is not None and bounds is not None:
                frames.append((outline, box_corners_m(*bounds)))
    finally:
        reader.close()
    poses = _poses(np.asarray(assets.DEFAULT_HEAD_M, dtype=float))
    anchor = np.asarray(CONTENT_ANCHOR_M, dtype=float)
    print(f"demo: {len(frames)} frames (every {args.step}th), {len(poses)} head poses")
    print(f"{'class':<12}{'eye':>11}{'box/eye':>9}{'hull/box':>10}{'min':>7}{'max':>7}{'points':>8}{'hull ms':>9}")
    for name, width, height in CLASSES:
        eye = View.stereo(2 * width, height, 60.0).eyes[0]
        shares, ratios = [], []
        for outline, corners in frames:
            for pose in poses:
                hull = content_box(outline, anchor, pose, eye, width, height, 0)
                box = content_box(corners, anchor, pose, eye, width, height, 0)
                if hull is None or box is None:
                    continue
                shares.append(hull.w * hull.h / (width * height))
                ratios.append(hull.w * hull.h / (box.w * box.h))
        points = statistics.median(len(o) for o, _ in frames)
        print(
            f"{name:<12}{f'{width}x{height}':>11}{statistics.median(shares):>9.3f}{statistics.median(ratios):>10.3f}"
            f"{min(ratios):>7.3f}{max(ratios):>7.3f}{points:>8.0f}{statistics.median(hull_ms):>9.2f}"
        )


if __name__ == "__main__":
    main()
