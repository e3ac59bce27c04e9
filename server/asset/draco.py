"""Static textured Draco mesh: ``NAME.drc`` (positions + TEX_COORD, Unity frame) beside ``NAME.png``."""

from __future__ import annotations

from pathlib import Path

import DracoPy
import numpy as np

from server.asset.errors import AssetError
from server.asset.image import read_texture
from server.asset.types import MeshFrame, TexturedMesh, check_mesh


def decode_mesh(data: bytes, path: Path, what: str = "mesh") -> MeshFrame:
    """Decode one Draco buffer into a MeshFrame; AssetError naming ``path`` when it is not a textured mesh."""
    if len(data) == 0:
        raise AssetError(path, f"{what}: empty Draco data")
    try:
        decoded = DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises its own FileTypeException / ValueError types
        raise AssetError(path, f"{what}: not a valid Draco mesh ({type(exc).__name__}: {exc})") from None
    faces = getattr(decoded, "faces", None)
    if faces is None or len(faces) == 0:
        raise AssetError(path, f"{what}: Draco data holds a point cloud, not a triangle mesh")
    uv = decoded.tex_coord
    if uv is None or len(uv) == 0:
        raise AssetError(path, f"{what}: Draco mesh has no TEX_COORD attribute (needed for the texture)")
    mesh = MeshFrame(
        positions_m=np.ascontiguousarray(decoded.points, dtype=np.float32),
        uv=np.ascontiguousarray(uv, dtype=np.float32),
        faces=np.ascontiguousarray(faces, dtype=np.uint32),
    )
    check_mesh(path, mesh, what)
    return mesh


def encode_mesh(mesh: MeshFrame, compression_level: int = 4) -> bytes:
    """Encode a MeshFrame as Draco (14-bit positions, 12-bit UVs; level 4 decodes fastest for its size)."""
    return bytes(
        DracoPy.encode(
            np.asarray(mesh.positions_m, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.uint32),
            quantization_bits=14,
            compression_level=compression_level,
            tex_coord=np.asarray(mesh.uv, dtype=np.float64),
            tex_coord_quantization_bits=12,
        )
    )


def texture_path_for(path: Path) -> Path:
    return path.with_suffix(".png")


def load_drc(path: Path) -> TexturedMesh:
    """Load ``path`` (.drc) and its texture ``path.with_suffix('.png')``."""
    if not path.is_file():
        raise AssetError(path, "file not found")
    tex_path = texture_path_for(path)
    if not tex_path.is_file():
        raise AssetError(tex_path, f"texture image for {path.name} not found (expected beside it, same name)")
    mesh = decode_mesh(path.read_bytes(), path)
    return TexturedMesh(path=path, mesh=mesh, texture=read_texture(tex_path))
