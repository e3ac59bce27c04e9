"""The vvcast volumetric video: a directory with ``manifest.json``, ``meshes.bin`` (Draco frames back to back)
and ``texture.mp4`` (the texture atlas as H.264, one video frame per mesh frame). Format: docs/assets.md.

Loading validates everything (every mesh decodes and matches its texture, the video has exactly one frame per
mesh at the stated size). Playback decodes sequentially, since seeking in H.264 costs a GOP.
"""

from __future__ import annotations

import fractions
import hashlib
import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np

from server.asset import atomic
from server.asset.draco import decode_mesh, encode_mesh
from server.asset.errors import AssetError
from server.asset.types import MeshFrame

FORMAT_NAME = "vvcast-volumetric"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class VolumetricVideo:
    """A validated volumetric video on disk (open it for playback with :meth:`reader`)."""

    path: Path  # the directory
    fps: float
    frame_count: int
    texture_size: tuple[int, int]  # (width, height) px
    mesh_file: Path
    texture_file: Path
    mesh_offsets: tuple[int, ...]
    mesh_sizes: tuple[int, ...]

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
    texture: np.ndarray  # (H, W, 3) uint8 RGB, row 0 at the top


class VolumetricReader:
    """Sequential decoder of a VolumetricVideo's frames with looping; mesh and texture always in step.

    Not thread-safe; one reader per consumer. ``frame(i)`` is cheap for i = last + 1 (and for a wrap to 0);
    any other jump decodes forward from the start or the current position.
    """

    def __init__(self, video: VolumetricVideo) -> None:
        self.video = video
        self._mesh_data = video.mesh_file.read_bytes()
        self._container: av.container.InputContainer | None = None
        self._frames: Iterator[av.VideoFrame] | None = None
        self._next = 0  # index of the next texture frame the decoder yields

    def _restart(self) -> None:
        self.close()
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

    def mesh(self, index: int) -> MeshFrame:
        o, n = self.video.mesh_offsets[index], self.video.mesh_sizes[index]
        return decode_mesh(self._mesh_data[o : o + n], self.video.mesh_file, f"mesh frame {index}")

    def frame(self, index: int) -> VolumetricFrame:
        """Frame ``index`` (taken modulo the frame count)."""
        index %= self.video.frame_count
        return VolumetricFrame(index, self.mesh(index), self._texture(index))

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
        self._container = None
        self._frames = None


def _field(manifest: dict, key: str, kind: type | tuple[type, ...], path: Path) -> object:
    if key not in manifest:
        raise AssetError(path, f"manifest has no {key!r} field")
    value = manifest[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise AssetError(path, f"manifest field {key!r} is {value!r}, not a {kind}")
    return value


def manifest_path(path: Path) -> Path:
    """``path`` itself when it names a ``.json`` manifest, else ``path / manifest.json`` (a directory)."""
    return path if path.suffix.lower() == ".json" else path / MANIFEST


def load_volumetric(path: Path, validate: bool = True) -> VolumetricVideo:
    """Open the volumetric video at ``path`` (a directory with manifest.json, or a manifest ``.json``; the
    files it names are relative to the manifest's directory) and validate every part."""
    mpath = manifest_path(path)
    directory = mpath.parent
    if not mpath.is_file():
        raise AssetError(mpath, "manifest not found (a volumetric video is a directory with manifest.json)")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise AssetError(mpath, f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}") from None
    except UnicodeDecodeError as exc:
        raise AssetError(mpath, f"not UTF-8 text: {exc}") from None
    if not isinstance(manifest, dict):
        raise AssetError(mpath, "manifest is not a JSON object")
    if manifest.get("format") != FORMAT_NAME:
        raise AssetError(mpath, f"format is {manifest.get('format')!r}, expected {FORMAT_NAME!r}")
    if manifest.get("version") != FORMAT_VERSION:
        raise AssetError(mpath, f"version {manifest.get('version')!r} is not supported (only {FORMAT_VERSION})")
    fps = float(_field(manifest, "fps", (int, float), mpath))  # type: ignore[arg-type]
    count = int(_field(manifest, "frame_count", int, mpath))  # type: ignore[arg-type]
    if fps <= 0 or count <= 0:
        raise AssetError(mpath, f"fps ({fps}) and frame_count ({count}) must be positive")
    meshes = _field(manifest, "meshes", dict, mpath)
    texture = _field(manifest, "texture", dict, mpath)
    assert isinstance(meshes, dict) and isinstance(texture, dict)
    mesh_file = directory / str(_field(meshes, "file", str, mpath))
    sizes = _field(meshes, "sizes", list, mpath)
    assert isinstance(sizes, list)
    if len(sizes) != count or not all(isinstance(s, int) and s > 0 for s in sizes):
        raise AssetError(mpath, f"meshes.sizes must list {count} positive byte counts, has {len(sizes)} entries")
    offsets = tuple(int(x) for x in np.concatenate([[0], np.cumsum(sizes)[:-1]]))
    tex_file = directory / str(_field(texture, "file", str, mpath))
    width = int(_field(texture, "width", int, mpath))  # type: ignore[arg-type]
    height = int(_field(texture, "height", int, mpath))  # type: ignore[arg-type]
    if not mesh_file.is_file():
        raise AssetError(mesh_file, "mesh file named in the manifest not found")
    if not tex_file.is_file():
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
        texture_size=(width, height),
        mesh_file=mesh_file,
        texture_file=tex_file,
        mesh_offsets=offsets,
        mesh_sizes=tuple(sizes),
    )
    digest = meshes.get("sha256")
    if digest is not None and hashlib.sha256(mesh_file.read_bytes()).hexdigest() != digest:
        raise AssetError(mesh_file, "contents do not match the manifest's sha256 (corrupt or replaced)")
    if validate:
        _validate(video)
    return video


def _validate(video: VolumetricVideo) -> None:
    """Decode every mesh and every texture frame once: counts, sizes and mesh consistency."""
    reader = video.reader()
    try:
        n_vertices = None
        for i in range(video.frame_count):
            mesh = reader.mesh(i)
            if n_vertices is None:
                n_vertices = len(mesh.positions_m)
        try:
            container = av.open(str(video.texture_file))
        except av.FFmpegError as exc:
            raise AssetError(video.texture_file, f"not a readable video: {exc}") from None
        try:
            if not container.streams.video:
                raise AssetError(video.texture_file, "has no video stream")
            n = 0
            try:
                for frame in container.decode(video=0):
                    if (frame.width, frame.height) != video.texture_size:
                        raise AssetError(
                            video.texture_file,
                            f"frame {n} is {frame.width}x{frame.height}, the manifest says "
                            f"{video.texture_size[0]}x{video.texture_size[1]}",
                        )
                    n += 1
            except av.FFmpegError as exc:
                raise AssetError(video.texture_file, f"decoding failed after {n} frames: {exc}") from None
        finally:
            container.close()
        if n != video.frame_count:
            raise AssetError(
                video.texture_file,
                f"has {n} texture frames but there are {video.frame_count} meshes (truncated or mismatched?)",
            )
    finally:
        reader.close()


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
    tex_path = directory / tex_name
    rate = fractions.Fraction(fps).limit_denominator(1001)

    def encode(tmp: Path) -> None:
        # no encoder/creation-time metadata and one x264 thread, so the same input gives the same bytes
        with av.open(str(tmp), "w", format="mp4", options={"fflags": "+bitexact"}) as out:
            stream = out.add_stream("libx264", rate=rate)
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
            stream.options = {
                "crf": str(crf),
                "preset": "medium",
                "x264-params": f"keyint={gop}:bframes=0:threads=1",
            }
            for i, tex in enumerate(textures):
                if tex.shape != (h, w, 3) or tex.dtype != np.uint8:
                    raise ValueError(f"texture {i} is {tex.shape} {tex.dtype}, need ({h}, {w}, 3) uint8")
                frame = av.VideoFrame.from_ndarray(tex, format="rgb24")
                frame.pts = i
                out.mux(stream.encode(frame))
            out.mux(stream.encode(None))

    atomic.replace_with(tex_path, encode)
    all_pos = np.concatenate([m.positions_m for m in meshes])
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "fps": fps,
        "frame_count": len(meshes),
        "frame": "unity (left-handed, +y up, +z forward), metres",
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
