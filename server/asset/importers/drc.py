"""Draco frames (``.drc``): a mesh with TEX_COORD (its texture an image with the frame's name beside it, or the
frame of a texture video in the directory, as Depthkit exports ``mesh-fNNNNN.drc`` beside an MP4 atlas), a mesh
with COLOR, or a point cloud with COLOR."""

from __future__ import annotations

from pathlib import Path

import DracoPy
import numpy as np

from server.asset.errors import AssetError
from server.asset.importers import textures
from server.asset.importers.source import SourceFrame, classify

#: stands for "this frame's texture is the matching frame of the sequence's texture video"
VIDEO_TEXTURE = Path("<texture video>")


def read_drc(path: Path, what: str = "frame", video_texture: bool = False) -> SourceFrame:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AssetError(path, f"{what}: unreadable ({exc})") from None
    if not data:
        raise AssetError(path, f"{what}: empty file")
    try:
        decoded = DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises its own FileTypeException / ValueError types
        raise AssetError(path, f"{what}: not a valid Draco file ({type(exc).__name__}: {exc})") from None
    points = getattr(decoded, "points", None)
    if points is None or len(points) == 0:
        raise AssetError(path, f"{what}: empty (no points)")
    faces = getattr(decoded, "faces", None)
    faces = None if faces is None or len(faces) == 0 else np.asarray(faces)
    uv = getattr(decoded, "tex_coord", None) if faces is not None else None
    uv = None if uv is None or len(uv) == 0 else np.asarray(uv)
    c = getattr(decoded, "colors", None)
    colours = None
    if c is not None and len(c):
        c = np.asarray(c)
        if np.issubdtype(c.dtype, np.floating):
            c = np.round(c * 255.0)
        colours = np.clip(c[:, :3], 0, 255).astype(np.uint8)
    texture: Path | None = None
    if uv is not None:
        texture = VIDEO_TEXTURE if video_texture else textures.beside(path)
    return classify(path, what, points, faces, uv, colours, texture)
