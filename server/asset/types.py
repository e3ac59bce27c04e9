"""Value types for loaded assets (geometry in the Unity frame, see docs/conventions.md and docs/assets.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class MeshFrame:
    """One triangle mesh, textured (``uv``) or vertex-coloured (``colours``); a textured mesh may carry both.

    Attributes:
        positions_m: (N, 3) float32 vertex positions, metres, Unity frame (left-handed, +y up, +z forward).
        uv: (N, 2) float32 texture coordinates, v = 0 at the BOTTOM row of the texture image; None for a
            vertex-coloured mesh.
        faces: (M, 3) uint32 vertex indices, counter-clockwise seen from outside (docs/assets.md).
        colours: (N, 3) uint8 RGB vertex colours, or None.
    """

    positions_m: np.ndarray
    uv: np.ndarray | None
    faces: np.ndarray
    colours: np.ndarray | None = None


@dataclass(frozen=True)
class TexturedMesh:
    """A static asset: one mesh and its texture, (H, W, 3) uint8 RGB with row 0 at the top of the image."""

    path: Path
    mesh: MeshFrame
    texture: np.ndarray


@dataclass(frozen=True)
class PointFrame:
    """One coloured point cloud: (N, 3) float32 positions (metres, Unity frame) and (N, 3) uint8 RGB colours."""

    positions_m: np.ndarray
    colours: np.ndarray


def bounds(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) per axis of (N, 3) positions, one column at a time: numpy's ``min(axis=0)`` on an (N, 3) array
    walks it with a 3-element inner loop and takes 15x as long (35 ms for 500k points)."""
    lo = np.array([positions[:, k].min() for k in range(positions.shape[1])], dtype=positions.dtype)
    hi = np.array([positions[:, k].max() for k in range(positions.shape[1])], dtype=positions.dtype)
    return lo, hi


def check_mesh(path: Path, mesh: MeshFrame, what: str = "mesh", need_uv: bool = True) -> None:
    """Raise AssetError (naming ``path`` and ``what``) unless the arrays are a consistent mesh: textured
    (``need_uv``) or else textured or vertex-coloured."""
    from server.asset.errors import AssetError

    p, uv, f, c = mesh.positions_m, mesh.uv, mesh.faces, mesh.colours
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise AssetError(path, f"{what}: vertex positions have shape {p.shape}, need (N, 3) with N > 0")
    if uv is None and (need_uv or c is None):
        raise AssetError(path, f"{what}: no texture coordinates" + ("" if need_uv else " and no vertex colours"))
    if uv is not None and uv.shape != (len(p), 2):
        raise AssetError(path, f"{what}: {len(p)} vertices but texture coordinates of shape {uv.shape}")
    if c is not None and c.shape != (len(p), 3):
        raise AssetError(path, f"{what}: {len(p)} vertices but vertex colours of shape {c.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise AssetError(path, f"{what}: faces have shape {f.shape}, need (M, 3) triangles with M > 0")
    if int(f.max()) >= len(p):
        raise AssetError(path, f"{what}: a face refers to vertex {int(f.max())} of {len(p)}")
    if not np.isfinite(p).all() or (uv is not None and not np.isfinite(uv).all()):
        raise AssetError(path, f"{what}: non-finite vertex positions or texture coordinates")


def check_points(path: Path, frame: PointFrame, what: str = "point cloud") -> None:
    """Raise AssetError unless ``frame`` is a non-empty, finite, coloured point cloud."""
    from server.asset.errors import AssetError

    p, c = frame.positions_m, frame.colours
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise AssetError(path, f"{what}: point positions have shape {p.shape}, need (N, 3) with N > 0")
    if c.shape != (len(p), 3):
        raise AssetError(path, f"{what}: {len(p)} points but colours of shape {c.shape}")
    if not np.isfinite(p).all():
        raise AssetError(path, f"{what}: non-finite point positions")
