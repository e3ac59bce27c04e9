"""``vvcast assets build|check|import``: make the demo content, load and validate assets, or import a user's
volumetric capture (the import machinery is server/asset/importer.py; this is its command line)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from assets import DEMO_DIR
from server.cli_common import add_quiet, non_negative_int, on_terminal, positive_float, print_error, progress_bar


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="generate the demo volumetric video and static meshes (deterministic)")
    b.add_argument("--out", type=Path, default=DEMO_DIR, help=f"output directory (default: {DEMO_DIR})")
    add_quiet(b, "no list of the files written")
    c = sub.add_parser("check", help="load and validate assets (default: the demo files)")
    c.add_argument("paths", nargs="*", type=Path, help="asset files or volumetric manifests/directories")
    c.add_argument("--dir", type=Path, default=DEMO_DIR, help="demo directory to check when no paths are given")
    add_quiet(c, "list only the assets that fail")
    i = sub.add_parser(
        "import",
        help="import a textured-mesh, vertex-coloured-mesh or point-cloud sequence (OBJ, PLY, GLB, DRC)",
        description="Import a capture's frames (a directory or a glob, ordered by the number in each name) into "
        "vvcast's volumetric format (docs/assets.md).",
    )
    i.add_argument("src", help="a directory of frame files, or a glob such as 'cap/frame_*.ply' (quote it)")
    i.add_argument("--out", type=Path, required=True, help="the volumetric video directory to write")
    i.add_argument("--fps", type=positive_float, default=30.0, help="frame rate of the sequence (default 30)")
    i.add_argument(
        "--frames",
        type=_frame_range,
        default=(None, None),
        metavar="START:STOP",
        help="import only these frames of the ordered sequence (0-based, STOP excluded; e.g. 0:300)",
    )
    i.add_argument(
        "--position-bits",
        type=int,
        default=None,
        help="Draco position quantisation in bits (default 14 for meshes, 11 for point clouds)",
    )
    i.add_argument("--uv-bits", type=int, default=12, help="Draco texture-coordinate quantisation (default 12)")
    i.add_argument(
        "--draco-level",
        type=int,
        default=1,
        choices=range(0, 11),
        metavar="0-10",
        help="Draco compression level for meshes (default 1: fast to decode)",
    )
    i.add_argument(
        "--atlas-size",
        type=_size,
        default=None,
        metavar="WxH",
        help="texture atlas size (default: the first texture's, shrunk to fit 1024x1024)",
    )
    i.add_argument(
        "--scale", type=positive_float, default=1.0, help="metres per source unit (e.g. 0.001 for millimetres)"
    )
    i.add_argument(
        "--handedness",
        choices=("right", "left"),
        default="right",
        help="frame of OBJ/PLY/DRC sources: right-handed (MeshLab, Blender, Open3D, trimesh; default) "
        "or left-handed Unity (as vvcast writes); GLB is right-handed by its specification",
    )
    i.add_argument("--up", choices=("y", "z"), default="y", help="up axis of OBJ/PLY/DRC sources (default y)")
    i.add_argument(
        "--recentre",
        action="store_true",
        help="move the first frame so its lowest point is on y = 0 and it is centred on x = z = 0",
    )
    i.add_argument(
        "--point-spacing-mm",
        type=positive_float,
        default=None,
        help="point spacing of a point cloud (default: measured on the first frame)",
    )
    i.add_argument(
        "--texture-video",
        type=Path,
        default=None,
        help="a Draco sequence's texture atlas video (default: the one video beside the frames)",
    )
    i.add_argument("--crf", type=int, default=18, help="H.264 quality of the atlas video (default 18)")
    i.add_argument(
        "--preset",
        default="veryfast",
        choices=X264_PRESETS,
        metavar="PRESET",
        help=f"x264 preset of the atlas video ({', '.join(X264_PRESETS)}; default veryfast)",
    )
    i.add_argument("--workers", type=non_negative_int, default=0, help="worker processes (default: one per CPU)")
    i.add_argument("--force", action="store_true", help="replace --out if it is a volumetric video already")
    i.add_argument(
        "--audio",
        type=Path,
        default=None,
        metavar="FILE",
        help="the capture's sound: WAV, FLAC, MP3, AAC, Opus or a video file's audio (stored as Opus)",
    )
    i.add_argument(
        "--audio-offset-ms",
        type=float,
        default=0.0,
        help="drop this much of the sound's start (negative: put this much silence before it)",
    )
    i.add_argument(
        "--audio-trim",
        action="store_true",
        help="cut a sound longer than the frames at their end, pad a shorter one with silence",
    )
    add_quiet(i, "no progress bar or summary")


#: libx264's speed presets (any other name fails only when the encoder opens, after frame 0 is read)
X264_PRESETS = (
    "ultrafast",
    "superfast",
    "veryfast",
    "faster",
    "fast",
    "medium",
    "slow",
    "slower",
    "veryslow",
    "placebo",
)
#: the largest atlas side taken: larger than any headset's texture limit, and a 100000x100000 atlas would ask for
#: tens of gigabytes before failing
MAX_ATLAS_PX = 8192


def _frame_range(text: str) -> tuple[int | None, int | None]:
    try:
        a, b = text.split(":")
        return (int(a) if a else None, int(b) if b else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not START:STOP (e.g. 0:300, 10:, :50)") from None


def _size(text: str) -> tuple[int, int]:
    try:
        parts = [int(x) for x in text.lower().split("x")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or min(parts) < 2 or parts[0] % 2 or parts[1] % 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not WxH with even sizes (e.g. 1024x1024, or 1024)")
    if max(parts) > MAX_ATLAS_PX:
        raise argparse.ArgumentTypeError(f"{text!r}: at most {MAX_ATLAS_PX} pixels a side")
    return parts[0], parts[1]


def _import(args: argparse.Namespace) -> int:
    from server.asset import AssetError
    from server.asset.audio import AudioFit
    from server.asset.importer import ImportOptions, import_sequence

    options = ImportOptions(
        fps=args.fps,
        frames=args.frames,
        position_bits=args.position_bits,
        uv_bits=args.uv_bits,
        draco_level=args.draco_level,
        atlas_size=args.atlas_size,
        scale=args.scale,
        handedness=args.handedness,
        up=args.up,
        recentre=args.recentre,
        point_spacing_m=None if args.point_spacing_mm is None else args.point_spacing_mm / 1000.0,
        texture_video=args.texture_video,
        crf=args.crf,
        preset=args.preset,
        workers=args.workers,
        force=args.force,
        audio=args.audio,
        audio_fit=AudioFit(args.audio_offset_ms, args.audio_trim),
    )
    # the bar appears at the first frame written: after the importer has checked the options and read frame 0
    try:
        with progress_bar("import", "frame", on_terminal(args.quiet)) as progress:
            summary = import_sequence(args.src, args.out, options, progress)
    except AssetError as exc:
        print_error("vvcast assets import", exc)
        return 2
    if args.quiet:
        return 0
    for line in summary.lines():
        print(line)
    return 0


def _check(paths: list[Path], quiet: bool = False) -> int:
    from server.asset import AssetError, TexturedMesh, VolumetricVideo, load
    from server.asset.audio import check_audio

    bad = 0
    for p in paths:
        try:
            asset = load(p)
            track = getattr(asset, "audio", None)
            sound = "" if track is None else f", {track.duration_s:.2f} s of {track.channels}-channel Opus sound"
            if track is not None:
                check_audio(track)
        except AssetError as exc:
            print(f"FAIL {exc}")
            bad += 1
            continue
        if quiet:
            continue
        if isinstance(asset, TexturedMesh):
            m = asset.mesh
            h, w = asset.texture.shape[:2]
            print(f"ok   {p}: {len(m.faces)} triangles, {len(m.positions_m)} vertices, texture {w}x{h}")
        elif isinstance(asset, VolumetricVideo) and asset.texture_size is not None:
            w, h = asset.texture_size
            print(f"ok   {p}: volumetric, {asset.frame_count} frames at {asset.fps:g} fps, atlas {w}x{h}{sound}")
        elif isinstance(asset, VolumetricVideo):
            print(f"ok   {p}: volumetric, {asset.frame_count} frames at {asset.fps:g} fps, vertex colours{sound}")
        else:
            print(
                f"ok   {p}: point cloud, {asset.frame_count} frames at {asset.fps:g} fps, "
                f"{asset.points_up_to(0, asset.levels):,} points in frame 0, {asset.levels} levels of detail{sound}"
            )
    return 1 if bad else 0


def run(args: argparse.Namespace) -> int:
    if args.action == "import":
        return _import(args)
    if args.action == "build":
        from assets.demo import build

        t0 = time.perf_counter()
        files = build(args.out)
        if not args.quiet:
            for f in files:
                print(f"wrote {f} ({f.stat().st_size / 1024:.0f} KiB)")
            print(f"built the demo assets in {time.perf_counter() - t0:.1f} s")
        return 0
    if args.paths:
        return _check(list(args.paths), args.quiet)
    from assets.demo import STATIC_NAMES, VIDEO_NAME

    demo = [args.dir / VIDEO_NAME, args.dir / STATIC_NAMES[0], args.dir / STATIC_NAMES[2]]
    return _check(demo, args.quiet)
