"""Draco: static textured meshes (``NAME.drc`` + ``NAME.png``), and the mesh and point-cloud frames of the
volumetric formats (docs/assets.md). Positions in metres, Unity frame."""

from __future__ import annotations

from pathlib import Path

import DracoPy
import numpy as np

from server.asset.errors import AssetError
from server.asset.image import read_texture
from server.asset.types import MeshFrame, PointFrame, TexturedMesh, check_mesh, check_points


def _decode(data: bytes, path: Path, what: str):
    if len(data) == 0:
        raise AssetError(path, f"{what}: empty Draco data")
    try:
        return DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises its own FileTypeException / ValueError types
        raise AssetError(path, f"{what}: not a valid Draco mesh ({type(exc).__name__}: {exc})") from None


def _colours(decoded) -> np.ndarray | None:
    c = getattr(decoded, "colors", None)
    if c is None or len(c) == 0:
        return None
    c = np.asarray(c)
    if c.ndim != 2 or c.shape[1] < 3:
        return None
    if c.dtype != np.uint8:  # Draco may store colours as floats in [0, 1] or as 16-bit integers
        scale = 255.0 if np.issubdtype(c.dtype, np.floating) else 255.0 / np.iinfo(c.dtype).max
        c = np.clip(np.round(c.astype(np.float64) * scale), 0, 255)
    return np.ascontiguousarray(c[:, :3], dtype=np.uint8)


def decode_mesh(data: bytes, path: Path, what: str = "mesh", need_uv: bool = True) -> MeshFrame:
    """Decode one Draco buffer into a MeshFrame; AssetError naming ``path`` when it is not a textured mesh (or,
    with ``need_uv=False``, a textured or vertex-coloured one)."""
    decoded = _decode(data, path, what)
    faces = getattr(decoded, "faces", None)
    if faces is None or len(faces) == 0:
        raise AssetError(path, f"{what}: Draco data holds a point cloud, not a triangle mesh")
    uv = decoded.tex_coord
    colours = _colours(decoded)
    if uv is None or len(uv) == 0:
        if need_uv or colours is None:
            raise AssetError(
                path,
                f"{what}: Draco mesh has no TEX_COORD attribute (needed for the texture)"
                + ("" if need_uv else " and no COLOR attribute"),
            )
        uv = None
    mesh = MeshFrame(
        positions_m=np.ascontiguousarray(decoded.points, dtype=np.float32),
        uv=None if uv is None else np.ascontiguousarray(uv, dtype=np.float32),
        faces=np.ascontiguousarray(faces, dtype=np.uint32),
        colours=colours,
    )
    check_mesh(path, mesh, what, need_uv=need_uv)
    return mesh


def encode_mesh(mesh: MeshFrame, compression_level: int = 4, position_bits: int = 14, uv_bits: int = 12) -> bytes:
    """Encode a MeshFrame as Draco (by default 14-bit positions, 12-bit UVs; level 4 decodes fastest for its
    size). Vertex colours, when present, go in a COLOR attribute."""
    return bytes(
        DracoPy.encode(
            np.asarray(mesh.positions_m, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.uint32),
            quantization_bits=position_bits,
            compression_level=compression_level,
            tex_coord=None if mesh.uv is None else np.asarray(mesh.uv, dtype=np.float64),
            tex_coord_quantization_bits=uv_bits if mesh.uv is not None else None,
            colors=None if mesh.colours is None else np.ascontiguousarray(mesh.colours, dtype=np.uint8),
        )
    )


def decode_points(data: bytes, path: Path, what: str = "point cloud") -> PointFrame:
    """Decode one Draco point cloud with per-point colours (a Draco mesh's vertices are accepted as points)."""
    decoded = _decode(data, path, what)
    points = getattr(decoded, "points", None)
    if points is None or len(points) == 0:
        raise AssetError(path, f"{what}: Draco data holds no points")
    colours = _colours(decoded)
    if colours is None:
        raise AssetError(path, f"{what}: Draco point cloud has no COLOR attribute (per-point colour needed)")
    frame = PointFrame(np.ascontiguousarray(points, dtype=np.float32), colours)
    check_points(path, frame, what)
    return frame


def encode_points(
    positions_m: np.ndarray,
    colours: np.ndarray,
    position_bits: int,
    origin_m: np.ndarray,
    range_m: float,
    compression_level: int = 1,
) -> bytes:
    """Encode coloured points as a Draco point cloud, keeping their order (sequential encoding: fast to decode,
    and small when the points are in a spatially coherent order), quantised on the grid ``origin_m`` +
    ``range_m`` shared by all chunks of a frame so that they line up exactly."""
    return bytes(
        DracoPy.encode(
            np.ascontiguousarray(positions_m, dtype=np.float32),
            quantization_bits=position_bits,
            compression_level=compression_level,
            quantization_range=float(range_m),
            quantization_origin=np.asarray(origin_m, dtype=np.float32),
            preserve_order=True,
            colors=np.ascontiguousarray(colours, dtype=np.uint8),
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
