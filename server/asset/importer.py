"""``vvcast assets import``: a user's capture (textured-mesh, vertex-coloured-mesh or point-cloud sequences in
OBJ/PLY/GLB/DRC, docs/assets.md) into the project's volumetric formats.

The frames are read and encoded in worker processes (one per core), in order, a bounded number ahead; the main
process writes them as they come (Draco meshes or point-cloud levels to one file, atlases through one H.264
encoder), so memory does not depend on the sequence's length. Everything is written into a staging directory
that replaces ``out`` only once the whole sequence is written and checked.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from server.asset.audio import AudioFit, add_to_manifest, decode, fit, write_opus
from server.asset.draco import encode_mesh
from server.asset.errors import AssetError
from server.asset.importers import buildingvolumes, find_frames, read_frame
from server.asset.importers.drc import VIDEO_TEXTURE, read_drc
from server.asset.importers.sequence import find_texture_video
from server.asset.importers.source import COLOURED, POINTS, TEXTURED, SourceFrame
from server.asset.importers.summary import ImportSummary
from server.asset.importers.textures import image_size, read_atlas
from server.asset.pointcloud import encode_levels, estimate_spacing, plan_levels
from server.asset.types import MeshFrame, PointFrame, bounds
from server.asset.writer import MeshVideoWriter, PointVideoWriter, staging

#: the default atlas is the first frame's texture size, shrunk to fit this square: a 2048 x 2048 atlas costs more
#: to decode, convert and upload per frame than a 2-core server has at 30 fps (docs/assets.md)
DEFAULT_MAX_ATLAS_PX = 1024
MESH_POSITION_BITS, POINT_POSITION_BITS = 14, 11
AUDIO_FILE = "audio.ogg"
__all__ = ["ImportOptions", "ImportSummary", "import_sequence"]


@dataclass(frozen=True)
class ImportOptions:
    """How to import (units in the names). ``frames`` is a (start, stop) slice of the ordered frame files."""

    fps: float = 30.0
    frames: tuple[int | None, int | None] = (None, None)
    position_bits: int | None = None  # Draco position quantisation; None: 14 for meshes, 11 for point clouds
    uv_bits: int = 12
    draco_level: int = 1  # Draco compression level 0-10 for meshes (1: fast to decode, 4x smaller than 0)
    atlas_size: tuple[int, int] | None = None  # (width, height); None: the first texture's, within 1024 x 1024
    scale: float = 1.0  # metres per source unit
    handedness: str = "right"  # of OBJ/PLY/DRC sources: "right" (y-up right-handed, mirrored) or "left" (Unity)
    up: str = "y"  # the source's up axis for OBJ/PLY/DRC: "y" or "z"
    recentre: bool = False  # move the first frame's feet to the origin (soles on y = 0, centred on x = z = 0)
    point_spacing_m: float | None = None  # None: measured on the first frame
    texture_video: Path | None = None  # a Draco sequence's atlas video; None: the one video beside the frames
    crf: int = 18
    preset: str = "veryfast"
    workers: int = 0  # 0: one per CPU
    force: bool = False  # replace an existing volumetric video at out
    audio: Path | None = None  # the soundtrack: any file with an audio stream (server/asset/audio.py)
    audio_fit: AudioFit = AudioFit()  # how the soundtrack is fitted to the frames' length


@dataclass(frozen=True)
class _Context:
    """What every frame's conversion needs to know, decided from the first frame."""

    kind: str
    first_name: str
    options: ImportOptions
    offset_m: np.ndarray
    atlas_size: tuple[int, int] | None = None
    spacing_m: float | None = None
    levels: int = 1
    video_texture: bool = False
    sequence: buildingvolumes.Sequence | None = None  # a Geometry Sequence Converter folder's sequence.json


@dataclass
class _Converted:
    index: int
    path: Path
    payload: list[bytes]
    counts: tuple[int, ...] = ()
    atlas: np.ndarray | None = None
    elements: int = 0
    triangles: int = 0
    lo: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hi: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cpu_s: float = 0.0


def _axes(frame: SourceFrame, options: ImportOptions) -> tuple[np.ndarray, bool]:
    """The frame's positions in the Unity frame (before the offset) and whether the winding must be reversed."""
    p = frame.positions.astype(np.float64) * options.scale
    if frame.right_handed is None:  # OBJ, PLY, DRC: the options say what the file's frame is
        if options.up == "z":
            p = np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1)  # rotate z-up onto y-up (same handedness)
        mirror = options.handedness == "right"
    else:
        mirror = frame.right_handed
    if mirror:
        p[:, 2] = -p[:, 2]
    return p, mirror


def _read(path: Path, index: int, video_texture: bool, sequence: buildingvolumes.Sequence | None) -> SourceFrame:
    what = f"frame {index}"
    if sequence is not None:
        return buildingvolumes.read_frame(sequence, path, what)
    if video_texture and path.suffix.lower() == ".drc":
        return read_drc(path, what, video_texture=True)
    return read_frame(path, what)


def _convert(path: Path, index: int, ctx: _Context) -> _Converted:
    """Read, check and encode one frame (runs in a worker process)."""
    c0 = time.process_time()
    out = _convert_frame(path, index, ctx)
    out.cpu_s = time.process_time() - c0
    return out


def _convert_frame(path: Path, index: int, ctx: _Context) -> _Converted:
    frame = _read(path, index, ctx.video_texture, ctx.sequence)
    if frame.kind != ctx.kind:
        hint = " (is its texture image missing?)" if frame.kind == COLOURED and ctx.kind == TEXTURED else ""
        raise AssetError(
            path,
            f"frame {index}: a {frame.kind}, but frame 0 ({ctx.first_name}) is a {ctx.kind}; "
            f"a sequence holds one kind{hint}",
        )
    p, mirror = _axes(frame, ctx.options)
    p = (p + ctx.offset_m).astype(np.float32)
    lo, hi = bounds(p)
    out = _Converted(index, path, [], elements=len(p), lo=lo, hi=hi)
    opts = ctx.options
    if frame.kind == POINTS:
        assert frame.colours is not None and ctx.spacing_m is not None
        bits = opts.position_bits or POINT_POSITION_BITS
        out.payload, out.counts = encode_levels(PointFrame(p, frame.colours), ctx.spacing_m, ctx.levels, bits)
        return out
    assert frame.faces is not None
    faces = frame.faces[:, ::-1] if mirror else frame.faces
    mesh = MeshFrame(
        p,
        frame.uv if frame.kind == TEXTURED else None,
        np.ascontiguousarray(faces),
        frame.colours if frame.kind == COLOURED else None,
    )
    out.payload = [encode_mesh(mesh, opts.draco_level, opts.position_bits or MESH_POSITION_BITS, opts.uv_bits)]
    out.triangles = len(faces)
    if frame.kind == TEXTURED and frame.texture is not VIDEO_TEXTURE:
        assert ctx.atlas_size is not None and frame.texture is not None
        name = frame.texture if isinstance(frame.texture, Path) else path
        out.atlas = read_atlas(frame.texture, ctx.atlas_size, f"frame {index}", name)
    return out


def _fit_atlas(size: tuple[int, int], limit: int) -> tuple[int, int]:
    w, h = size
    s = min(1.0, limit / max(w, h))
    return max(2, int(w * s) // 2 * 2), max(2, int(h * s) // 2 * 2)


def _video_atlases(video: Path, size: tuple[int, int], start: int, count: int) -> Iterator[np.ndarray]:
    """Frames start .. start + count - 1 of a texture video, as atlas frames."""
    import av

    try:
        container = av.open(str(video))
    except av.FFmpegError as exc:
        raise AssetError(video, f"texture video unreadable: {exc}") from None
    try:
        if not container.streams.video:
            raise AssetError(video, "the texture video has no video stream")
        n = 0
        try:
            for frame in container.decode(video=0):
                if n >= start:
                    yield read_atlas(frame.to_ndarray(format="rgb24"), size, f"texture video frame {n}", video)
                n += 1
                if n >= start + count:
                    return
        except av.FFmpegError as exc:
            raise AssetError(video, f"texture video frame {n} unreadable: {exc}") from None
        raise AssetError(video, f"the texture video has {n} frames, the sequence {start + count} meshes")
    finally:
        container.close()


def import_sequence(
    src: str | Path,
    out: Path,
    options: ImportOptions = ImportOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Import the frames of ``src`` (a directory or a glob) into the volumetric video directory ``out``.

    ``progress(done, total)`` is called after each frame. Raises AssetError (naming the file and frame) for bad
    input; ``out`` is then left as it was.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    if options.fps <= 0:
        raise AssetError(out, f"--fps must be positive, got {options.fps}")
    if options.handedness not in ("right", "left") or options.up not in ("y", "z"):
        raise AssetError(out, f"handedness {options.handedness!r} / up {options.up!r}: use right|left and y|z")
    for name, value, lo, hi in (
        ("--position-bits", options.position_bits or MESH_POSITION_BITS, 1, 30),
        ("--uv-bits", options.uv_bits, 1, 30),
        ("--draco-level", options.draco_level, 0, 10),
        ("--crf", options.crf, 0, 51),
    ):
        if not lo <= value <= hi:
            raise AssetError(out, f"{name} {value} is outside {lo}..{hi}")
    if not options.scale > 0 or (options.point_spacing_m is not None and not options.point_spacing_m > 0):
        raise AssetError(out, "--scale and --point-spacing-mm must be positive")
    files = find_frames(src)
    start, stop = options.frames
    chosen = files[slice(start, stop)]
    if not chosen:
        raise AssetError(Path(str(src)), f"the frame range {start}:{stop} selects none of its {len(files)} frames")
    first_index = files.index(chosen[0])
    sound = None  # read and fitted before any frame: a bad soundtrack fails at once
    if options.audio is not None:
        sound = fit(decode(options.audio), len(chosen) / options.fps, 1 / options.fps, options.audio_fit, options.audio)
    video = options.texture_video
    if video is None and chosen[0].suffix.lower() == ".drc":
        video = find_texture_video(chosen[0].parent)
    video_texture = video is not None and chosen[0].suffix.lower() == ".drc"
    sequence = buildingvolumes.find_sequence(chosen)
    first = _read(chosen[0], 0, video_texture, sequence)
    p0, _ = _axes(first, options)
    offset = np.zeros(3)
    if options.recentre:
        lo, hi = bounds(p0)
        offset = -np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    ctx = _Context(first.kind, chosen[0].name, options, offset, video_texture=video_texture, sequence=sequence)
    if first.kind == TEXTURED:
        if options.atlas_size is not None:
            w, h = options.atlas_size
            if w < 2 or h < 2 or w % 2 or h % 2:
                raise AssetError(out, f"--atlas-size {w}x{h}: width and height must be even and at least 2")
            atlas = (w, h)
        elif video_texture:
            import av

            with av.open(str(video)) as c:
                s = c.streams.video[0]
                atlas = _fit_atlas((s.codec_context.width, s.codec_context.height), DEFAULT_MAX_ATLAS_PX)
        elif isinstance(first.texture, np.ndarray):
            atlas = _fit_atlas((first.texture.shape[1], first.texture.shape[0]), DEFAULT_MAX_ATLAS_PX)
        else:
            assert isinstance(first.texture, Path)
            atlas = _fit_atlas(image_size(first.texture, "frame 0"), DEFAULT_MAX_ATLAS_PX)
        ctx = replace(ctx, atlas_size=atlas)
    elif first.kind == POINTS:
        spacing = options.point_spacing_m or estimate_spacing(p0 * 1.0)
        if not spacing > 0:
            raise AssetError(chosen[0], f"frame 0: point spacing {spacing} m is not positive")
        levels = len(plan_levels(p0.astype(np.float32), spacing).counts)
        ctx = replace(ctx, spacing_m=spacing, levels=levels)
    del first, p0
    workers = options.workers or os.cpu_count() or 1
    workers = max(1, min(workers, len(chosen)))
    elements, triangles, sizes = [], [], []
    texture_bytes = 0
    worker_cpu_s = 0.0
    with staging(out, replace=options.force) as tmp:
        pool = None
        if workers > 1 and len(chosen) >= 4:
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=_worker_context())
        try:
            if ctx.kind == POINTS:
                assert ctx.spacing_m is not None
                plan = plan_levels(np.zeros((1, 3), np.float32), ctx.spacing_m, ctx.levels)
                writer: MeshVideoWriter | PointVideoWriter = PointVideoWriter(tmp, options.fps, plan.spacing_m)
            else:
                writer = MeshVideoWriter(
                    tmp, options.fps, ctx.atlas_size, crf=options.crf, preset=options.preset, threads=workers
                )
            atlases = (
                _video_atlases(video, ctx.atlas_size, first_index, len(chosen))  # type: ignore[arg-type]
                if video_texture
                else None
            )
            try:
                for done, conv in enumerate(_in_order(chosen, ctx, pool, 2 * workers), start=1):
                    if isinstance(writer, PointVideoWriter):
                        writer.add(conv.payload, conv.counts, conv.lo, conv.hi)
                    else:
                        atlas_frame = conv.atlas
                        if atlases is not None:
                            atlas_frame = next(atlases)
                        writer.add(conv.payload[0], conv.lo, conv.hi, atlas_frame)
                    elements.append(conv.elements)
                    triangles.append(conv.triangles)
                    sizes.append(sum(len(b) for b in conv.payload))
                    if pool is not None:
                        worker_cpu_s += conv.cpu_s
                    if progress is not None:
                        progress(done, len(chosen))
                manifest = writer.finish()
                if sound is not None:
                    add_to_manifest(manifest, write_opus(tmp / AUDIO_FILE, sound))
            except BaseException:
                writer.close()
                raise
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        if ctx.kind != POINTS:
            tex = tmp / "texture.mp4"
            texture_bytes = tex.stat().st_size if tex.is_file() else 0
        _check_written(manifest)
        box = (tuple(writer.bounds.lo.tolist()), tuple(writer.bounds.hi.tolist()))
    notes = () if sequence is None else buildingvolumes.bounds_notes(sequence, box, options.scale, offset)
    if sound is not None:
        notes += (f"audio: {sound.duration_s:.3f} s, {sound.channels} channel(s), stored as Opus ({AUDIO_FILE})",)
    stat = lambda xs: (int(min(xs)), int(np.median(xs)), int(max(xs)))  # noqa: E731
    return ImportSummary(
        out=out,
        kind=ctx.kind,
        frames=len(chosen),
        fps=options.fps,
        elements=stat(elements),
        triangles=stat(triangles),
        bytes_per_frame=(sum(sizes) + texture_bytes) / len(chosen),
        texture_bytes=texture_bytes,
        atlas_size=ctx.atlas_size,
        levels=ctx.levels,
        spacing_m=ctx.spacing_m,
        bounds_m=box,
        seconds=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0 + worker_cpu_s,
        notes=notes,
    )


def _worker_context() -> multiprocessing.context.BaseContext:
    """Workers from a fork server (a clean process with the readers imported) where there is one: forking the
    caller itself can hang a worker on a lock that one of its threads (an encoder's, a test runner's) held."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["server.asset.importer"])
        return ctx
    return multiprocessing.get_context("spawn")


def _in_order(files: list[Path], ctx: _Context, pool: ProcessPoolExecutor | None, ahead: int) -> Iterator[_Converted]:
    """The converted frames in order, at most ``ahead`` in flight in the pool (or one by one without one)."""
    if pool is None:
        for i, path in enumerate(files):
            yield _convert(path, i, ctx)
        return
    pending: deque[Future[_Converted]] = deque()
    it = iter(enumerate(files))
    for i, path in it:
        pending.append(pool.submit(_convert, path, i, ctx))
        if len(pending) >= ahead:
            break
    while pending:
        result = pending.popleft().result()
        nxt = next(it, None)
        if nxt is not None:
            pending.append(pool.submit(_convert, nxt[1], nxt[0], ctx))
        yield result


def _check_written(manifest: Path) -> None:
    """Open what was written the way the server will, decoding its first and last frames."""
    from server.asset.volumetric import VolumetricVideo, load_volumetric

    video = load_volumetric(manifest, validate=False)
    reader = video.reader()
    try:
        for i in sorted({0, video.frame_count - 1}):
            if isinstance(video, VolumetricVideo):
                reader.mesh(i)
            else:
                reader.frame(i)
    finally:
        reader.close()
    if isinstance(video, VolumetricVideo) and video.texture_file is not None:
        import av

        with av.open(str(video.texture_file)) as c:
            n = sum(1 for p in c.demux(video=0) if p.size)
        if n != video.frame_count:
            raise AssetError(video.texture_file, f"wrote {n} texture frames for {video.frame_count} meshes")
