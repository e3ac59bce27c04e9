"""Asset loaders: one ``load(path)`` for every supported format (like trimesh's exchange/).

- ``NAME.drc`` + ``NAME.png``: a static textured Draco mesh (server/asset/draco.py)
- ``.glb`` / ``.gltf``: glTF with KHR_draco_mesh_compression or plain buffers (server/asset/glb.py)
- a directory with ``manifest.json``, or a manifest ``NAME.json``: a volumetric video of meshes
  (server/asset/volumetric.py) or of point clouds (server/asset/pointcloud.py)

Importing a user's capture (OBJ/PLY/GLB/DRC sequences) into these formats: server/asset/importer.py.

Every loader validates what it reads and raises :class:`AssetError` naming the file and the fault.
"""

from __future__ import annotations

from pathlib import Path

from server.asset.errors import AssetError
from server.asset.pointcloud import PointCloudFrame, PointCloudReader, PointCloudVideo
from server.asset.types import MeshFrame, PointFrame, TexturedMesh
from server.asset.volumetric import VolumetricFrame, VolumetricReader, VolumetricVideo

Asset = TexturedMesh | VolumetricVideo | PointCloudVideo

__all__ = [
    "Asset",
    "AssetError",
    "MeshFrame",
    "PointCloudFrame",
    "PointCloudReader",
    "PointCloudVideo",
    "PointFrame",
    "TexturedMesh",
    "VolumetricFrame",
    "VolumetricReader",
    "VolumetricVideo",
    "load",
]


def load(path: str | Path) -> Asset:
    """Load the asset at ``path``, choosing the loader from the file name (see the module docstring)."""
    p = Path(path)
    if p.is_dir() or p.suffix.lower() == ".json":
        from server.asset.volumetric import load_volumetric

        return load_volumetric(p)
    suffix = p.suffix.lower()
    if suffix == ".drc":
        from server.asset.draco import load_drc

        return load_drc(p)
    if suffix in (".glb", ".gltf"):
        from server.asset.glb import load_glb

        return load_glb(p)
    if not p.exists():
        raise AssetError(p, "not found")
    raise AssetError(
        p,
        f"unknown asset type {suffix!r}: use .drc (+ .png), .glb/.gltf or a volumetric video "
        "(.json manifest or its directory)",
    )
