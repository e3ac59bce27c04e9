"""Finding a sequence's frame files: a directory or a glob, in the order of the number in each name."""

from __future__ import annotations

import glob
import re
from pathlib import Path

from server.asset.errors import AssetError

FRAME_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".drc")
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".webm")
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def frame_number(path: Path) -> int | None:
    """The last run of digits in the file's stem (``mesh-f00012`` -> 12, ``longdress_vox10_1051`` -> 1051)."""
    m = _NUMBER.search(path.stem)
    return int(m.group(1)) if m else None


def find_frames(src: str | Path) -> list[Path]:
    """The frame files of ``src`` (a directory, or a glob pattern such as ``cap/frame_*.ply``), ordered by the
    number in their names. AssetError when there are none, they mix formats, or numbers are missing or repeat."""
    text = str(src)
    if any(ch in text for ch in "*?["):
        files = [Path(p) for p in glob.glob(text) if Path(p).is_file()]
        where = Path(text).parent
        if not files:
            raise AssetError(text, "the pattern matches no files")
    else:
        where = Path(text)
        if not where.exists():
            raise AssetError(where, "not found")
        if where.is_file():
            files = [where]
        else:
            files = [p for p in where.iterdir() if p.is_file() and not p.name.startswith(".")]
    frames = [p for p in files if p.suffix.lower() in FRAME_SUFFIXES]
    if not frames:
        raise AssetError(where, f"holds no frame files ({', '.join(FRAME_SUFFIXES)})")
    suffixes = sorted(
        {p.suffix.lower() for p in frames} - {".gltf"}
        | ({".glb"} if any(p.suffix.lower() == ".gltf" for p in frames) else set())
    )
    if len(suffixes) > 1:
        raise AssetError(
            where,
            f"holds frames of several formats ({', '.join(suffixes)}): give a glob for one, "
            f"e.g. '{where}/*{suffixes[0]}'",
        )
    if len(frames) == 1:
        return frames
    numbered = [(frame_number(p), p) for p in frames]
    missing = [p.name for n, p in numbered if n is None]
    if missing:
        raise AssetError(where, f"frame file {missing[0]} has no number in its name (frames are ordered by it)")
    numbered.sort(key=lambda item: (item[0], item[1].name))
    for (a, pa), (b, pb) in zip(numbered, numbered[1:], strict=False):
        if a == b:
            raise AssetError(where, f"frames {pa.name} and {pb.name} have the same number {a}")
    return [p for _, p in numbered]


def find_texture_video(directory: Path) -> Path | None:
    """The one texture video beside a Draco sequence (Depthkit's layout), or None; AssetError if several."""
    videos = sorted(p for p in directory.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
    if len(videos) > 1:
        raise AssetError(directory, f"holds several videos ({', '.join(p.name for p in videos)}): pass --texture-video")
    return videos[0] if videos else None
