"""What a source reader returns: one frame as its file stores it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.asset.errors import AssetError

#: the three kinds of frame a sequence can hold (all its frames must be of one kind)
TEXTURED, COLOURED, POINTS = "textured mesh", "vertex-coloured mesh", "point cloud"


@dataclass(frozen=True)
class SourceFrame:
    """One source frame, in the source file's own coordinates (converted to the Unity frame by the importer).

    Attributes:
        path: the frame file.
        kind: TEXTURED, COLOURED or POINTS.
        positions: (N, 3) float32 vertex or point positions, source units and axes.
        faces: (M, 3) uint32 triangles (counter-clockwise seen from outside in the source's own frame), or None
            for a point cloud.
        uv: (N, 2) float32 texture coordinates (v = 0 at the bottom row), or None.
        colours: (N, 3) uint8 RGB per vertex or point, or None.
        texture: the texture image: a path to read, a decoded (H, W, 3) uint8 RGB array, or None.
        right_handed: True when the format defines the frame as right-handed y-up (glTF), False when the file
            is already in the Unity frame, None when the format says nothing (the importer's --handedness).
    """

    path: Path
    kind: str
    positions: np.ndarray
    faces: np.ndarray | None = None
    uv: np.ndarray | None = None
    colours: np.ndarray | None = None
    texture: Path | np.ndarray | None = None
    right_handed: bool | None = None

    @property
    def count(self) -> int:
        return len(self.positions)


def classify(
    path: Path,
    what: str,
    positions: np.ndarray,
    faces: np.ndarray | None,
    uv: np.ndarray | None,
    colours: np.ndarray | None,
    texture: Path | np.ndarray | None,
    right_handed: bool | None = None,
) -> SourceFrame:
    """Check a reader's arrays and decide the frame's kind; AssetError naming ``path`` and ``what`` when the
    arrays are empty, inconsistent, non-finite or out of range, or a textured mesh has no texture image."""
    p = np.ascontiguousarray(positions, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise AssetError(path, f"{what}: empty (no vertices or points)")
    if not np.isfinite(p).all():
        bad = int(np.flatnonzero(~np.isfinite(p).all(axis=1))[0])
        raise AssetError(path, f"{what}: vertex {bad} has a non-finite position {p[bad].tolist()}")
    if colours is not None:
        colours = np.ascontiguousarray(colours, dtype=np.uint8)
        if colours.shape != (len(p), 3):
            raise AssetError(path, f"{what}: {len(p)} vertices but colours of shape {colours.shape}")
    if faces is not None and len(faces) == 0:
        faces = None if uv is None else faces
    if faces is None:
        if colours is None:
            raise AssetError(
                path,
                f"{what}: a point cloud without per-point colours (red, green, blue), which vvcast draws; colour it "
                "first (CloudCompare: Edit > Colors, or a scalar field's Convert to RGB; Open3D: paint_uniform_color)",
            )
        return SourceFrame(path, POINTS, p, colours=colours, right_handed=right_handed)
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise AssetError(path, f"{what}: empty (no triangles)")
    if f.min() < 0 or int(f.max()) >= len(p):
        worst = int(f.max()) if int(f.max()) >= len(p) else int(f.min())
        raise AssetError(
            path, f"{what}: a face refers to vertex {worst}, but there are {len(p)} vertices (0..{len(p) - 1})"
        )
    f = np.ascontiguousarray(f, dtype=np.uint32)
    if uv is not None:
        uv = np.ascontiguousarray(uv, dtype=np.float32)
        if uv.shape != (len(p), 2):
            raise AssetError(path, f"{what}: {len(p)} vertices but texture coordinates of shape {uv.shape}")
        if not np.isfinite(uv).all():
            raise AssetError(path, f"{what}: non-finite texture coordinates")
        if texture is None:
            if colours is not None:
                return SourceFrame(path, COLOURED, p, f, None, colours, right_handed=right_handed)
            raise AssetError(
                path,
                f"{what}: has texture coordinates but names no texture image (and has no vertex colours); "
                "put the image beside it with the frame's name, or name it in the file",
            )
        return SourceFrame(path, TEXTURED, p, f, uv, colours, texture, right_handed)
    if colours is None:
        raise AssetError(
            path,
            f"{what}: a mesh with neither texture coordinates nor vertex colours; export it with its texture "
            "(and texture coordinates) or with vertex colours",
        )
    return SourceFrame(path, COLOURED, p, f, None, colours, right_handed=right_handed)
