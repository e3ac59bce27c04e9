"""GLB / glTF frames, read with trimesh: textured meshes (base-colour texture, plain or
KHR_draco_mesh_compression), vertex-coloured meshes (COLOR_0) and point clouds (mode POINTS with COLOR_0).
glTF is right-handed with +y up by its specification: the importer mirrors z into the Unity frame. Meshes with
different textures are packed into one texture (packing.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from server.asset.errors import AssetError
from server.asset.importers.packing import Cell, pack
from server.asset.importers.source import SourceFrame, classify


def read_gltf(path: Path, what: str = "frame") -> SourceFrame:
    try:
        scene = trimesh.load(path, force="scene", process=False)
    except Exception as exc:  # trimesh raises many types for a bad file
        raise AssetError(path, f"{what}: not a readable glTF/GLB ({type(exc).__name__}: {exc})") from None
    geometry = scene.dump() if scene.geometry else []
    meshes = [g for g in geometry if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    clouds = [g for g in geometry if isinstance(g, trimesh.PointCloud) and len(g.vertices)]
    if not meshes and not clouds:
        raise AssetError(path, f"{what}: empty (holds no triangle mesh or point cloud)")
    if meshes and clouds:
        raise AssetError(path, f"{what}: holds both meshes and point clouds; one kind per frame")
    if clouds:
        pos = np.concatenate([np.asarray(c.vertices) for c in clouds])
        cols = [getattr(c, "colors", None) for c in clouds]
        if any(c is None or len(c) == 0 for c in cols):
            raise AssetError(path, f"{what}: a point cloud without per-point colours (COLOR_0)")
        return classify(path, what, pos, None, None, np.concatenate([np.asarray(c)[:, :3] for c in cols]), None, True)
    positions, uvs, faces, colours, images = [], [], [], [], []
    offset = 0
    for m in meshes:
        visual = m.visual
        uv = getattr(visual, "uv", None)
        material = getattr(visual, "material", None)
        image = None
        if material is not None:
            image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
        if uv is not None and image is not None:
            uvs.append(np.asarray(uv))
            images.append(image)
        elif getattr(visual, "kind", None) == "vertex":
            colours.append(np.asarray(visual.vertex_colors)[:, :3])
        else:
            raise AssetError(
                path, f"{what}: a mesh has neither a base-colour texture with coordinates nor vertex colours"
            )
        positions.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + offset)
        offset += len(m.vertices)
    if uvs and colours:
        raise AssetError(path, f"{what}: mixes textured and vertex-coloured meshes; one kind per frame")
    by_id: dict[int, np.ndarray] = {}  # meshes often share one image object: decoded once
    for image in images:
        if id(image) not in by_id:
            by_id[id(image)] = np.asarray(image.convert("RGB"), dtype=np.uint8)
    decoded = [by_id[id(image)] for image in images]
    keys = [(a.shape, a.tobytes()) if len(by_id) > 1 else id(a) for a in decoded]
    distinct = list(dict.fromkeys(keys))
    if len(distinct) > 1:  # one texture per frame: the meshes' textures packed into one (packing.py)
        f = np.concatenate(faces)
        cell = [distinct.index(k) for k in keys]
        tri_cell = np.concatenate([np.full(len(x), c) for x, c in zip(faces, cell, strict=True)])
        corners = f.ravel()
        cells = [Cell(f"texture {c}", image=decoded[keys.index(k)]) for c, k in enumerate(distinct)]
        p = np.concatenate(positions)
        packed = pack(p, None, corners, np.concatenate(uvs)[corners], np.repeat(tri_cell, 3), cells, path, what)
        return classify(path, what, packed.positions, packed.faces, packed.uv, None, packed.texture, True)
    texture = decoded[0] if decoded else None
    return classify(
        path,
        what,
        np.concatenate(positions),
        np.concatenate(faces),
        np.concatenate(uvs) if uvs else None,
        np.concatenate(colours) if colours else None,
        texture,
        True,
    )
