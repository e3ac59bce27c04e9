"""Writers of the volumetric formats frame by frame (memory independent of the sequence's length), into a
staging directory that replaces the output only when the whole sequence is written (docs/assets.md)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from server.asset.errors import AssetError
from server.asset.manifest import FORMAT_NAME, FORMAT_VERSION, FRAME_DESCRIPTION, MANIFEST
from server.asset.pointcloud import POINTS_FILE
from server.asset.volumetric import AtlasEncoder

MESH_FILE, TEXTURE_FILE = "meshes.bin", "texture.mp4"


@contextlib.contextmanager
def staging(out: Path, replace: bool = False) -> Iterator[Path]:
    """A fresh directory beside ``out`` to write into; on success it becomes ``out`` (an existing ``out`` is
    replaced only with ``replace``, and must then be a volumetric video or empty), on any failure it is removed
    and ``out`` is left as it was."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise AssetError(out, "--out exists and is not a directory")
        if any(out.iterdir()):
            if not replace:
                raise AssetError(out, "--out exists and is not empty (pass --force to replace it)")
            if not (out / MANIFEST).is_file():
                raise AssetError(out, "--out is not a volumetric video (no manifest.json): not replacing it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.importing-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class _Bounds:
    def __init__(self) -> None:
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)

    def add(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.lo = np.minimum(self.lo, lo)
        self.hi = np.maximum(self.hi, hi)

    def json(self) -> list[list[float]]:
        return [np.round(self.lo, 4).tolist(), np.round(self.hi, 4).tolist()]


class MeshVideoWriter:
    """Appends Draco meshes (and their atlas frames) to ``directory``'s meshes.bin (and texture.mp4)."""

    def __init__(
        self,
        directory: Path,
        fps: float,
        atlas_size: tuple[int, int] | None,
        crf: int = 18,
        preset: str = "veryfast",
        threads: int = 2,
    ) -> None:
        self.directory, self.fps, self.atlas_size = directory, fps, atlas_size
        self.sizes: list[int] = []
        self.bounds = _Bounds()
        self._sha = hashlib.sha256()
        self._meshes = (directory / MESH_FILE).open("wb")
        self._atlas = None
        if atlas_size is not None:
            w, h = atlas_size
            self._atlas = AtlasEncoder(
                directory / TEXTURE_FILE, w, h, fps, crf=crf, preset=preset, threads=threads, pix_fmt="yuv444p"
            )

    def add(self, draco: bytes, lo: np.ndarray, hi: np.ndarray, atlas: np.ndarray | None) -> None:
        if (atlas is None) != (self._atlas is None):
            raise ValueError("a textured video needs an atlas frame with every mesh, a vertex-coloured one none")
        self._meshes.write(draco)
        self._sha.update(draco)
        self.sizes.append(len(draco))
        self.bounds.add(lo, hi)
        if self._atlas is not None:
            self._atlas.add(atlas)

    def finish(self) -> Path:
        self._meshes.close()
        if self._atlas is not None:
            self._atlas.close()
        manifest: dict = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "kind": "mesh",
            "colour": "texture" if self._atlas is not None else "vertex",
            "fps": self.fps,
            "frame_count": len(self.sizes),
            "frame": FRAME_DESCRIPTION,
            "bounds_m": self.bounds.json(),
            "meshes": {"file": MESH_FILE, "codec": "draco", "sizes": self.sizes, "sha256": self._sha.hexdigest()},
        }
        if self.atlas_size is not None:
            w, h = self.atlas_size
            manifest["texture"] = {"file": TEXTURE_FILE, "codec": "h264", "width": w, "height": h}
        path = self.directory / MANIFEST
        path.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        return path

    def close(self) -> None:
        """Release the files without writing a manifest (after a failure)."""
        self._meshes.close()
        if self._atlas is not None:
            with contextlib.suppress(Exception):
                self._atlas.close()


class PointVideoWriter:
    """Appends each frame's Draco level chunks to ``directory``'s points.bin."""

    def __init__(self, directory: Path, fps: float, spacing_m: tuple[float, ...]) -> None:
        self.directory, self.fps, self.spacing_m = directory, fps, spacing_m
        self.sizes: list[list[int]] = []
        self.counts: list[list[int]] = []
        self.bounds = _Bounds()
        self._sha = hashlib.sha256()
        self._file = (directory / POINTS_FILE).open("wb")

    def add(self, chunks: list[bytes], counts: tuple[int, ...], lo: np.ndarray, hi: np.ndarray) -> None:
        if len(chunks) != len(self.spacing_m) or len(counts) != len(chunks):
            raise ValueError(f"need {len(self.spacing_m)} level chunks, got {len(chunks)}")
        for chunk in chunks:
            self._file.write(chunk)
            self._sha.update(chunk)
        self.sizes.append([len(c) for c in chunks])
        self.counts.append([int(n) for n in counts])
        self.bounds.add(lo, hi)

    def finish(self) -> Path:
        self._file.close()
        manifest = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "kind": "points",
            "fps": self.fps,
            "frame_count": len(self.sizes),
            "frame": FRAME_DESCRIPTION,
            "bounds_m": self.bounds.json(),
            "points": {
                "file": POINTS_FILE,
                "codec": "draco",
                "spacing_m": [round(s, 6) for s in self.spacing_m],
                "sizes": self.sizes,
                "counts": self.counts,
                "sha256": self._sha.hexdigest(),
            },
        }
        path = self.directory / MANIFEST
        path.write_text(json.dumps(manifest, separators=(",", ":")) + "\n", encoding="utf-8")
        return path

    def close(self) -> None:
        self._file.close()
