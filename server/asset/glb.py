"""GLB / glTF with KHR_draco_mesh_compression (or plain) and a base-colour texture, read with trimesh.

glTF is right-handed (+y up, the asset's front faces +z); vvcast assets are in the Unity frame, so the loader
mirrors z (``p_unity = (x, y, -z)``, docs/conventions.md) and the writer does the inverse. A glTF model whose
front faces +z therefore faces -z (towards a viewer at the origin) once loaded, as the demo figure does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from server.asset import atomic
from server.asset.errors import AssetError
from server.asset.types import MeshFrame, TexturedMesh, check_mesh

_MIRROR_Z = np.array([1.0, 1.0, -1.0])


def load_glb(path: Path) -> TexturedMesh:
    """Load a GLB/glTF holding one textured mesh (several are concatenated; all must share one texture)."""
    if not path.is_file():
        raise AssetError(path, "file not found")
    try:
        scene = trimesh.load(path, force="scene", process=False)
    except Exception as exc:  # trimesh raises many types for a bad file
        raise AssetError(path, f"not a readable glTF/GLB ({type(exc).__name__}: {exc})") from None
    meshes = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh)] if scene.geometry else []
    if not meshes:
        raise AssetError(path, "holds no triangle mesh")
    positions, uvs, faces, texture = [], [], [], None
    offset = 0
    for m in meshes:
        uv = getattr(m.visual, "uv", None)
        material = getattr(m.visual, "material", None)
        image = None
        if material is not None:
            image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        if uv is None or image is None:
            raise AssetError(path, "a mesh has no texture coordinates or no base-colour texture")
        if texture is None:
            texture = np.ascontiguousarray(np.asarray(image.convert("RGB"), dtype=np.uint8))
        positions.append(np.asarray(m.vertices) * _MIRROR_Z)
        uvs.append(np.asarray(uv))
        faces.append(np.asarray(m.faces)[:, ::-1] + offset)  # the mirror flips the winding: flip it back
        offset += len(m.vertices)
    mesh = MeshFrame(
        positions_m=np.ascontiguousarray(np.concatenate(positions), dtype=np.float32),
        uv=np.ascontiguousarray(np.concatenate(uvs), dtype=np.float32),
        faces=np.ascontiguousarray(np.concatenate(faces), dtype=np.uint32),
    )
    check_mesh(path, mesh)
    assert texture is not None
    return TexturedMesh(path=path, mesh=mesh, texture=texture)


def write_glb(path: Path, mesh: MeshFrame, texture: np.ndarray, draco: bool = True) -> None:
    """Write ``mesh`` (Unity frame) and ``texture`` as GLB, Draco-compressed (KHR_draco_mesh_compression)."""
    material = trimesh.visual.material.PBRMaterial(
        baseColorTexture=Image.fromarray(texture), metallicFactor=0.0, roughnessFactor=1.0
    )
    visual = trimesh.visual.TextureVisuals(uv=np.asarray(mesh.uv, dtype=np.float64), material=material)
    tm = trimesh.Trimesh(
        vertices=np.asarray(mesh.positions_m, dtype=np.float64) * _MIRROR_Z,
        faces=np.asarray(mesh.faces)[:, ::-1],
        visual=visual,
        process=False,
    )
    data = trimesh.exchange.gltf.export_glb(trimesh.Scene(tm), extension_draco=draco)
    atomic.write_bytes(path, data)
