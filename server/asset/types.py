"""Value types for loaded assets (geometry in the Unity frame, see docs/conventions.md and docs/assets.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class MeshFrame:
    """One textured triangle mesh.

    Attributes:
        positions_m: (N, 3) float32 vertex positions, metres, Unity frame (left-handed, +y up, +z forward).
        uv: (N, 2) float32 texture coordinates, v = 0 at the BOTTOM row of the texture image.
        faces: (M, 3) uint32 vertex indices.
    """

    positions_m: np.ndarray
    uv: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class TexturedMesh:
    """A static asset: one mesh and its texture, (H, W, 3) uint8 RGB with row 0 at the top of the image."""

    path: Path
    mesh: MeshFrame
    texture: np.ndarray


def check_mesh(path: Path, mesh: MeshFrame, what: str = "mesh") -> None:
    """Raise AssetError (naming ``path`` and ``what``) unless the arrays are a consistent textured mesh."""
    from server.asset.errors import AssetError

    p, uv, f = mesh.positions_m, mesh.uv, mesh.faces
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise AssetError(path, f"{what}: vertex positions have shape {p.shape}, need (N, 3) with N > 0")
    if uv.shape != (len(p), 2):
        raise AssetError(path, f"{what}: {len(p)} vertices but texture coordinates of shape {uv.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise AssetError(path, f"{what}: faces have shape {f.shape}, need (M, 3) triangles with M > 0")
    if int(f.max()) >= len(p):
        raise AssetError(path, f"{what}: a face refers to vertex {int(f.max())} of {len(p)}")
    if not (np.isfinite(p).all() and np.isfinite(uv).all()):
        raise AssetError(path, f"{what}: non-finite vertex positions or texture coordinates")
