"""``vvcast assets build|check``: make the demo content, or load and validate it."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from assets import DEMO_DIR


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="generate the demo volumetric video and static meshes (deterministic)")
    b.add_argument("--out", type=Path, default=DEMO_DIR, help=f"output directory (default: {DEMO_DIR})")
    c = sub.add_parser("check", help="load and validate assets (default: the demo files)")
    c.add_argument("paths", nargs="*", type=Path, help="asset files or volumetric manifests/directories")
    c.add_argument("--dir", type=Path, default=DEMO_DIR, help="demo directory to check when no paths are given")


def _check(paths: list[Path]) -> int:
    from server.asset import AssetError, TexturedMesh, load

    bad = 0
    for p in paths:
        try:
            asset = load(p)
        except AssetError as exc:
            print(f"FAIL {exc}")
            bad += 1
            continue
        if isinstance(asset, TexturedMesh):
            m = asset.mesh
            h, w = asset.texture.shape[:2]
            print(f"ok   {p}: {len(m.faces)} triangles, {len(m.positions_m)} vertices, texture {w}x{h}")
        else:
            w, h = asset.texture_size
            print(f"ok   {p}: volumetric, {asset.frame_count} frames at {asset.fps:g} fps, atlas {w}x{h}")
    return 1 if bad else 0


def run(args: argparse.Namespace) -> int:
    if args.action == "build":
        from assets.demo import build

        t0 = time.perf_counter()
        files = build(args.out)
        for f in files:
            print(f"wrote {f} ({f.stat().st_size / 1024:.0f} KiB)")
        print(f"built the demo assets in {time.perf_counter() - t0:.1f} s")
        return 0
    if args.paths:
        return _check(list(args.paths))
    from assets.demo import STATIC_NAMES, VIDEO_NAME

    demo = [args.dir / VIDEO_NAME, args.dir / STATIC_NAMES[0], args.dir / STATIC_NAMES[2]]
    return _check(demo)
