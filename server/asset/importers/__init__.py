"""Readers of the source formats a volumetric capture arrives in, one module per format behind one function
(as trimesh's ``exchange/``): :func:`read_frame` reads one frame file (OBJ + MTL + image, PLY, GLB/glTF, DRC)
into a :class:`~server.asset.importers.source.SourceFrame`; :func:`find_frames` lists a sequence's frame files
in the order of the number in their names. Every reader raises ``AssetError`` naming the file (and frame) for
bad input. The whole import (these readers, the atlas, the writers) is :mod:`server.asset.importer`.
"""

from __future__ import annotations

from pathlib import Path

from server.asset.errors import AssetError
from server.asset.importers.sequence import FRAME_SUFFIXES, find_frames
from server.asset.importers.source import SourceFrame

__all__ = ["FRAME_SUFFIXES", "SourceFrame", "find_frames", "read_frame"]


def read_frame(path: Path, what: str = "frame") -> SourceFrame:
    """Read one frame file, choosing the reader from its suffix. Geometry comes back as the file stores it
    (the importer converts it to the Unity frame); textures are read, not yet resized."""
    suffix = path.suffix.lower()
    if not path.is_file():
        raise AssetError(path, f"{what}: file not found")
    if suffix == ".obj":
        from server.asset.importers.obj import read_obj

        return read_obj(path, what)
    if suffix == ".ply":
        from server.asset.importers.ply import read_ply

        return read_ply(path, what)
    if suffix in (".glb", ".gltf"):
        from server.asset.importers.gltf import read_gltf

        return read_gltf(path, what)
    if suffix == ".drc":
        from server.asset.importers.drc import read_drc

        return read_drc(path, what)
    raise AssetError(path, f"{what}: unknown frame format {suffix!r} (use {', '.join(FRAME_SUFFIXES)})")
