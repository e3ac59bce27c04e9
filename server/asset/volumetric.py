"""The vvcast volumetric video of meshes: a directory with ``manifest.json``, ``meshes.bin`` (Draco frames back
to back) and, for a textured video, ``texture.mp4`` (the texture atlas as H.264, one video frame per mesh frame);
a vertex-coloured video has no texture file. The point-cloud kind is in server/asset/pointcloud.py. Format:
docs/assets.md.

Loading validates everything (every mesh decodes and matches its texture, the video has exactly one frame per
mesh at the stated size), once per process for the same files (server/asset/manifest.py). Playback reads each
frame's mesh from disk when it is needed (memory independent of the sequence's length) and decodes the texture
sequentially, since seeking in H.264 costs a GOP.
"""

from __future__ import annotations

import fractions
import hashlib
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from server.asset import atomic
from server.asset.audio import AudioTrack, read_audio
from server.asset.draco import decode_mesh, encode_mesh
from server.asset.errors import AssetError
from server.asset.manifest import (
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAME_DESCRIPTION,
    MANIFEST,
    cached,
    field,
    file_sha256,
    manifest_path,
    read_manifest,
    remember,
)
from server.asset.types import MeshFrame

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "MANIFEST", "AtlasEncoder", "VolumetricFrame", "VolumetricReader"]
__all__ += ["VolumetricVideo", "load_volumetric", "manifest_path", "write_volumetric"]


@dataclass(frozen=True)
class VolumetricVideo:
    """A validated volumetric video of meshes on disk (open it for playback with :meth:`reader`).

    ``colour`` is "texture" (meshes with UVs, atlas in ``texture_file``) or "vertex" (meshes with vertex colours;
    ``texture_file`` and ``texture_size`` are None).
    """

    path: Path  # the directory
    fps: float
    frame_count: int
    texture_size: tuple[int, int] | None  # (width, height) px
    mesh_file: Path
    texture_file: Path | None
    mesh_offsets: tuple[int, ...]
    mesh_sizes: tuple[int, ...]
    colour: str = "texture"
    audio: AudioTrack | None = None  # the soundtrack (server/asset/audio.py), None: silent

    @property
    def duration_s(self) -> float:
        return self.frame_count / self.fps

    def index_at(self, t_s: float) -> int:
        """The frame shown at playback time ``t_s`` seconds (loops at the video's own frame rate)."""
        return int(np.floor(t_s * self.fps + 1e-9)) % self.frame_count

    def reader(self) -> VolumetricReader:
        return VolumetricReader(self)


@dataclass(frozen=True)
class VolumetricFrame:
    index: int
    mesh: MeshFrame
    #: (H, W, 3) uint8 RGB, row 0 at the top, as decoded; (H, W, 4) RGBA once a playback prepared it for upload
    #: (server/render/decoded_frame.py); None for a vertex-coloured video
    texture: np.ndarray | None
    #: asset-local points (m) whose convex hull holds the mesh, the content viewport's outline
    #: (server/render/content_box.py ``with_outline``, on the playback's decoder thread); None: not computed
    outline_m: np.ndarray | None = None


class VolumetricReader:
    """Sequential decoder of a VolumetricVideo's frames with looping; mesh and texture always in step.

    Reads one mesh at a time from the file (``os.pread``), so its memory does not grow with the sequence. Not
    thread-safe; one reader per consumer. ``frame(i)`` is cheap for i = last + 1 (and for a wrap to 0); any other
    jump decodes the texture forward from the start or the current position.
    """

    def __init__(self, video: VolumetricVideo) -> None:
        self.video = video
        self._fd: int | None = os.open(video.mesh_file, os.O_RDONLY)
        self._container: av.container.InputContainer | None = None
        self._frames: Iterator[av.VideoFrame] | None = None
        self._next = 0  # index of the next texture frame the decoder yields

    def _restart(self) -> None:
        self._close_video()
        assert self.video.texture_file is not None
        self._container = av.open(str(self.video.texture_file))
        self._frames = self._container.decode(video=0)
        self._next = 0

    def _texture(self, index: int) -> np.ndarray:
        if self._frames is None or index < self._next:
            self._restart()
        assert self._frames is not None
        while True:
            try:
                frame = next(self._frames)
            except (StopIteration, av.FFmpegError) as exc:
                raise AssetError(self.video.texture_file, f"texture frame {self._next} unreadable: {exc}") from None
            i = self._next
            self._next += 1
            if i == index:
                return frame.to_ndarray(format="rgb24")

    def mesh_bytes(self, index: int) -> bytes:
        if self._fd is None:
            raise RuntimeError("VolumetricReader used after close()")
        o, n = self.video.mesh_offsets[index], self.video.mesh_sizes[index]
        data = os.pread(self._fd, n, o)
        if len(data) != n:
            raise AssetError(self.video.mesh_file, f"mesh frame {index}: file truncated ({len(data)} of {n} bytes)")
        return data

    def mesh(self, index: int) -> MeshFrame:
        return decode_mesh(
            self.mesh_bytes(index),
            self.video.mesh_file,
            f"mesh frame {index}",
            need_uv=self.video.colour == "texture",
        )

    def frame(self, index: int) -> VolumetricFrame:
        """Frame ``index`` (taken modulo the frame count)."""
        index %= self.video.frame_count
        texture = self._texture(index) if self.video.colour == "texture" else None
        return VolumetricFrame(index, self.mesh(index), texture)

    def _close_video(self) -> None:
        if self._container is not None:
            self._container.close()
        self._container = None
        self._frames = None

    def close(self) -> None:
        self._close_video()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def load_volumetric(path: Path, validate: bool = True):  # -> VolumetricVideo | PointCloudVideo
    """Open the volumetric video at ``path`` (a directory with manifest.json, or a manifest ``.json``; the
    files it names are relative to the manifest's directory) and validate every part. A point-cloud video
    (``"kind": "points"``) is loaded by server/asset/pointcloud.py."""
    mpath, manifest = read_manifest(path)
    kind = manifest.get("kind", "mesh")
    if kind == "points":
        from server.asset.pointcloud import load_pointcloud

        return load_pointcloud(mpath, manifest, validate)
    if kind != "mesh":
        raise AssetError(mpath, f"kind {kind!r} is not 'mesh' or 'points'")
    directory = mpath.parent
    fps = float(field(manifest, "fps", (int, float), mpath))  # type: ignore[arg-type]
    count = int(field(manifest, "frame_count", int, mpath))  # type: ignore[arg-type]
    if fps <= 0 or count <= 0:
        raise AssetError(mpath, f"fps ({fps}) and frame_count ({count}) must be positive")
    colour = manifest.get("colour", "texture")
    if colour not in ("texture", "vertex"):
        raise AssetError(mpath, f"colour {colour!r} is not 'texture' or 'vertex'")
    meshes = field(manifest, "meshes", dict, mpath)
    assert isinstance(meshes, dict)
    mesh_file = directory / str(field(meshes, "file", str, mpath))
    sizes = field(meshes, "sizes", list, mpath)
    assert isinstance(sizes, list)
    if len(sizes) != count or not all(isinstance(s, int) and s > 0 for s in sizes):
        raise AssetError(mpath, f"meshes.sizes must list {count} positive byte counts, has {len(sizes)} entries")
    offsets = tuple(int(x) for x in np.concatenate([[0], np.cumsum(sizes)[:-1]]))
    tex_file, tex_size = None, None
    if colour == "texture":
        texture = field(manifest, "texture", dict, mpath)
        assert isinstance(texture, dict)
        tex_file = directory / str(field(texture, "file", str, mpath))
        width = int(field(texture, "width", int, mpath))  # type: ignore[arg-type]
        height = int(field(texture, "height", int, mpath))  # type: ignore[arg-type]
        tex_size = (width, height)
    if not mesh_file.is_file():
        raise AssetError(mesh_file, "mesh file named in the manifest not found")
    if tex_file is not None and not tex_file.is_file():
        raise AssetError(tex_file, "texture video named in the manifest not found")
    actual = mesh_file.stat().st_size
    if actual != sum(sizes):
        raise AssetError(
            mesh_file,
            f"{actual} bytes but the manifest lists {sum(sizes)} (truncated or from another video?)",
        )
    video = VolumetricVideo(
        path=directory,
        fps=fps,
        frame_count=count,
        texture_size=tex_size,
        mesh_file=mesh_file,
        texture_file=tex_file,
        mesh_offsets=offsets,
        mesh_sizes=tuple(sizes),
        colour=colour,
        audio=read_audio(manifest, mpath, count / fps, 1.0 / fps),
    )
    files = [mpath, mesh_file] + ([tex_file] if tex_file is not None else [])
    if validate and cached(files) == video:
        return video
    digest = meshes.get("sha256")
    if digest is not None and file_sha256(mesh_file) != digest:
        raise AssetError(mesh_file, "contents do not match the manifest's sha256 (corrupt or replaced)")
    if validate:
        _validate(video, full=digest is None)
        remember(files, video)
    return video


def _validate(video: VolumetricVideo, full: bool = True) -> None:
    """Decode every mesh and every texture frame once: counts, sizes and mesh consistency. Without ``full`` (the
    mesh file matched the manifest's sha256, i.e. it holds what the writer wrote), decode the first and the last
    mesh and the first texture frame, and count the video's frames without decoding them: a 300-frame capture of 100k
    triangles with a 1024 x 1024 atlas would otherwise take tens of seconds to open."""
    reader = video.reader()
    try:
        for i in range(video.frame_count) if full else sorted({0, video.frame_count - 1}):
            reader.mesh(i)
    finally:
        reader.close()
    if video.texture_file is None:
        return
    try:
        container = av.open(str(video.texture_file))
    except av.FFmpegError as exc:
        raise AssetError(video.texture_file, f"not a readable video: {exc}") from None
    try:
        if not container.streams.video:
            raise AssetError(video.texture_file, "has no video stream")
        n = 0
        try:
            if not full:
                ctx = container.streams.video[0].codec_context
                if (ctx.width, ctx.height) != video.texture_size:
                    assert video.texture_size is not None
                    raise AssetError(
                        video.texture_file,
                        f"frames are {ctx.width}x{ctx.height}, the manifest says "
                        f"{video.texture_size[0]}x{video.texture_size[1]}",
                    )
                n = sum(1 for packet in container.demux(video=0) if packet.size)  # no B-frames: one per frame
                with av.open(str(video.texture_file)) as again:
                    next(again.decode(video=0))
            else:
                for frame in container.decode(video=0):
                    if (frame.width, frame.height) != video.texture_size:
                        assert video.texture_size is not None
                        raise AssetError(
                            video.texture_file,
                            f"frame {n} is {frame.width}x{frame.height}, the manifest says "
                            f"{video.texture_size[0]}x{video.texture_size[1]}",
                        )
                    n += 1
        except (av.FFmpegError, StopIteration) as exc:
            raise AssetError(video.texture_file, f"decoding failed after {n} frames: {exc}") from None
    finally:
        container.close()
    if n != video.frame_count:
        raise AssetError(
            video.texture_file,
            f"has {n} texture frames but there are {video.frame_count} meshes (truncated or mismatched?)",
        )


class AtlasEncoder:
    """Writes texture atlases as H.264 (no B-frames, a GOP of ``gop``), one frame at a time, into an MP4 at
    ``path``. ``threads=1`` with ``fflags=+bitexact`` gives byte-identical output for the same input.

    ``pix_fmt`` "yuv420p" (the demo's) or "yuv444p": 4:2:0 alone caps a painted atlas's hard colour edges at
    about 35 dB PSNR, so imported captures keep full-resolution chroma (High 4:4:4; decoded by the same player).
    """

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        fps: float,
        crf: int = 16,
        gop: int = 30,
        preset: str = "medium",
        threads: int = 1,
        pix_fmt: str = "yuv420p",
    ) -> None:
        if width % 2 or height % 2 or width < 2 or height < 2:
            raise ValueError(f"texture size {width}x{height} must be even for H.264 4:2:0")
        self.width, self.height = width, height
        self.frames = 0
        self._out = av.open(str(path), "w", format="mp4", options={"fflags": "+bitexact"})
        self._stream = self._out.add_stream("libx264", rate=fractions.Fraction(fps).limit_denominator(1001))
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, pix_fmt
        self._stream.options = {
            "crf": str(crf),
            "preset": preset,
            "x264-params": f"keyint={gop}:bframes=0:threads={threads}",
        }

    def add(self, rgb: np.ndarray) -> None:
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ValueError(
                f"texture {self.frames} is {rgb.shape} {rgb.dtype}, need ({self.height}, {self.width}, 3) uint8"
            )
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames
        self._out.mux(self._stream.encode(frame))
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file."""
        if self._out is None:
            return
        try:
            self._out.mux(self._stream.encode(None))
        finally:
            self._out.close()
            self._out = None


def write_volumetric(
    target: Path,
    meshes: Sequence[MeshFrame],
    textures: Sequence[np.ndarray],
    fps: float,
    crf: int = 16,
    gop: int = 30,
) -> VolumetricVideo:
    """Write a volumetric video (meshes in the Unity frame, textures (H, W, 3) uint8 RGB).

    ``target`` is a directory (gets manifest.json, meshes.bin, texture.mp4) or a manifest path ``NAME.json``
    (gets NAME.json, NAME.meshes.bin, NAME.texture.mp4 beside it). The output is byte-for-byte deterministic.
    Sequences too long to hold in memory are written frame by frame by server/asset/writer.py.
    """
    if len(meshes) != len(textures) or not meshes:
        raise ValueError(f"need as many textures as meshes (> 0), got {len(meshes)} and {len(textures)}")
    h, w = textures[0].shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"texture size {w}x{h} must be even for H.264 4:2:0")
    mpath = manifest_path(target)
    directory = mpath.parent
    prefix = "" if mpath.name == MANIFEST else mpath.stem + "."
    mesh_name, tex_name = f"{prefix}meshes.bin", f"{prefix}texture.mp4"
    directory.mkdir(parents=True, exist_ok=True)
    blobs = [encode_mesh(m) for m in meshes]
    mesh_bytes = b"".join(blobs)
    atomic.write_bytes(directory / mesh_name, mesh_bytes)

    def encode(tmp: Path) -> None:
        encoder = AtlasEncoder(tmp, w, h, fps, crf=crf, gop=gop)
        try:
            for tex in textures:
                encoder.add(tex)
        finally:
            encoder.close()

    atomic.replace_with(directory / tex_name, encode)
    all_pos = np.concatenate([m.positions_m for m in meshes])
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "fps": fps,
        "frame_count": len(meshes),
        "frame": FRAME_DESCRIPTION,
        "bounds_m": [all_pos.min(axis=0).round(4).tolist(), all_pos.max(axis=0).round(4).tolist()],
        "meshes": {
            "file": mesh_name,
            "codec": "draco",
            "sizes": [len(b) for b in blobs],
            "sha256": hashlib.sha256(mesh_bytes).hexdigest(),
        },
        "texture": {"file": tex_name, "codec": "h264", "width": w, "height": h},
    }
    atomic.write_bytes(mpath, (json.dumps(manifest, indent=1) + "\n").encode("utf-8"))
    return load_volumetric(mpath)
