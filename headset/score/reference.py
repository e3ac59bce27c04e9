"""The reference of the seen-picture score: the content drawn by the server's own renderer (server.render) at the
true head pose of the display time, each eye alone at its full requested size, without compression, foveation or
frame tag, from the same volumetric video frame as the frame shown (``frame.content_frame``).

Poses are Unity-frame (the fake headset's convention), quaternions scalar last (x, y, z, w).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from predictor.pose import Pose
from server.asset import Asset, TexturedMesh, load
from server.render.view import EyeView, View


@dataclass(frozen=True)
class AssetIdentity:
    """Which content a run showed: the asset's path and name, its frame count and the SHA-256 of its file (a
    volumetric video's manifest), so that a run is never scored against other content."""

    path: str
    name: str
    frame_count: int
    sha256: str

    @classmethod
    def of(cls, path: Path, asset: Asset | None = None) -> AssetIdentity:
        """The identity of the asset at ``path`` (loaded here unless given); AssetError when it cannot be read."""
        asset = asset if asset is not None else load(path)
        digest_file = path / "manifest.json" if path.is_dir() else path
        frames = 1 if isinstance(asset, TexturedMesh) else int(asset.frame_count)
        sha = hashlib.sha256(digest_file.read_bytes()).hexdigest()
        return cls(str(path), path.stem if path.suffix else path.name, frames, sha)

    def to_json(self) -> dict[str, Any]:
        return {"path": self.path, "name": self.name, "frame_count": self.frame_count, "sha256": self.sha256}

    def differs(self, other: dict[str, Any]) -> str | None:
        """What differs between this identity and a run's recorded one (None: the same content)."""
        for key in ("name", "frame_count", "sha256"):
            if other.get(key) != getattr(self, key):
                return f"{key} {other.get(key)!r} in the run, {getattr(self, key)!r} in {self.path}"
        return None


class ContentMissing(Exception):
    """The reference cannot be drawn for a frame: ``str()`` says why (counted and named by the score)."""


@dataclass(frozen=True)
class EyeSpec:
    """One eye at its full requested size: (4, 4) OpenGL projection (row-major) and its offset from the head (head
    frame, Unity, m)."""

    width_px: int
    height_px: int
    projection: np.ndarray
    eye_offset_m: tuple[float, float, float]


class ReferenceRenderer:
    """Draws references of one asset. Owns a GL context: create, use and close it on one thread (one per scoring
    process)."""

    def __init__(self, asset_path: Path, backend: str = "auto") -> None:
        from server.render.renderer import Renderer

        # every point of a point cloud (no budget: the reference is not drawn live) and each frame waited for
        self._renderer = Renderer(asset_path, backend=backend, tag=False, max_points=None, wait_for_frames=True)
        self.asset = self._renderer.asset

    @property
    def frame_count(self) -> int:
        return self._renderer.frame_count

    def content_time_s(self, content_frame: int | None) -> float | None:
        """The playback time (s) that draws video frame ``content_frame`` (its middle); ContentMissing for an index
        the asset does not have, or no index for a video."""
        if isinstance(self.asset, TexturedMesh):
            return None
        if content_frame is None:
            raise ContentMissing("the frame message gave no content_frame for a volumetric video")
        if not 0 <= content_frame < self.asset.frame_count:
            raise ContentMissing(f"content frame {content_frame} is not in the asset's 0..{self.asset.frame_count - 1}")
        return (content_frame + 0.5) / self.asset.fps

    def render_eye(
        self,
        content_frame: int | None,
        position_m: tuple[float, float, float] | np.ndarray,
        orientation_xyzw: tuple[float, float, float, float] | np.ndarray,
        eye: EyeSpec,
    ) -> np.ndarray:
        """(height_px, width_px, 3) uint8 RGB: the eye at the head pose (Unity, x, y, z, w), untagged."""
        t_s = self.content_time_s(content_frame)
        view = View(eye.width_px, eye.height_px, (EyeView(eye.projection, np.asarray(eye.eye_offset_m)),))
        pose = Pose(0.0, np.asarray(position_m, dtype=float), np.asarray(orientation_xyzw, dtype=float))
        return self._renderer.render(pose, view, t_s=t_s)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> ReferenceRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
