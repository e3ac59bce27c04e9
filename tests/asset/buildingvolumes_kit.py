"""Writes folders in the shape BuildingVolumes' Geometry Sequence Converter (version 1.2.2) writes them, as its
published samples are: ``sequence.json``; binary little-endian PLY frames whose headers list the vertex's float
lines without the ``property`` keyword and always list normals (and, for meshes, s t), whatever the data holds;
positions already mirrored into Unity's frame; textured meshes with one DXT1 DDS per frame (written by Pillow, as
texconv's ``-f DXT1 -m 1`` writes them: a 128-byte header, one mip level) named apart from the frames
(``baked_object_000.ply`` with ``baked_texture_000.dds``), and an ``.astc`` beside each."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

COMMENT = "comment Exported for use in Unity Geometry Streaming Plugin"


@dataclass
class Frame:
    """One frame as the converter's input held it, in the Unity frame (metres)."""

    positions: np.ndarray  # (N, 3)
    colours: np.ndarray | None = None  # (N, 3) uint8, point clouds
    normals: np.ndarray | None = None  # (N, 3)
    uv: np.ndarray | None = None  # (N, 2), v = 0 at the bottom of the texture
    faces: np.ndarray | None = None  # (M, 3)
    texture: np.ndarray | None = None  # (H, W, 3) uint8, row 0 at the top


def _header(n_vertices: int, n_faces: int | None) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", COMMENT, f"element vertex {n_vertices}"]
    lines += [f"float {axis}" for axis in ("x", "y", "z", "nx", "ny", "nz")]
    if n_faces is None:
        lines += [f"property uchar {c}" for c in ("red", "green", "blue", "alpha")]
    else:
        lines += ["float s", "float t", f"element face {n_faces}", "property list uchar uint vertex_indices"]
    return ("\n".join(lines) + "\nend_header\n").encode("ascii")


def _vertex_bytes(frame: Frame, normals: bool, compressed: bool, centre: np.ndarray, size: np.ndarray) -> bytes:
    f = "<f2" if compressed else "<f4"
    fields: list[tuple] = [("p", f, (3,))]
    if normals:
        fields.append(("n", f, (3,)))
    if frame.faces is None:
        fields.append(("c", "u1", (3 if compressed else 4,)))
    if frame.uv is not None:
        fields.append(("uv", f, (2,)))
    rec = np.zeros(len(frame.positions), np.dtype(fields))
    rec["p"] = (frame.positions - centre) / size if compressed else frame.positions
    if normals:
        rec["n"] = frame.normals
    if frame.faces is None:
        rec["c"][:, :3] = frame.colours  # alpha 0, as the samples hold it
    if frame.uv is not None:
        rec["uv"] = frame.uv
    return rec.tobytes()


def write_sequence(
    out: Path,
    frames: list[Frame],
    normals: bool = False,
    compressed: bool = False,
    dds: bool = True,
    astc: bool = True,
    names: tuple[str, str] = ("baked_object_{:03d}.ply", "baked_texture_{:03d}"),
) -> dict:
    """Write ``frames`` to the folder ``out``; returns the sequence.json written."""
    out.mkdir(parents=True, exist_ok=True)
    mesh = frames[0].faces is not None
    lo = np.min([f.positions.min(axis=0) for f in frames], axis=0)
    hi = np.max([f.positions.max(axis=0) for f in frames], axis=0)
    centre, size = (lo + hi) / 2, hi - lo
    headers, vertices, indices = [], [], []
    for i, frame in enumerate(frames):
        header = _header(len(frame.positions), len(frame.faces) if mesh else None)
        body = _vertex_bytes(frame, normals, compressed, centre, size)
        if mesh:
            tri = np.zeros(len(frame.faces), np.dtype([("n", "u1"), ("i", "<u4", (3,))]))
            tri["n"], tri["i"] = 3, frame.faces
            body += tri.tobytes()
        (out / names[0].format(i)).write_bytes(header + body)
        headers.append(len(header))
        vertices.append(len(frame.positions))
        indices.append(3 * len(frame.faces) if mesh else 0)
    width = height = data_dds = data_astc = 0
    if mesh:
        height, width = frames[0].texture.shape[:2]
        for i, frame in enumerate(frames):
            stem = out / names[1].format(i)
            if dds:
                Image.fromarray(frame.texture).save(stem.with_suffix(".dds"), "DDS", pixel_format="DXT1")
                data_dds = stem.with_suffix(".dds").stat().st_size - 128
            if astc:  # astcenc's 16-byte header and 6x6 blocks of 16 bytes (contents not decoded by vvcast)
                blocks = -(-width // 6) * -(-height // 6)
                head = (
                    b"\x13\xab\xa1\x5c"
                    + bytes([6, 6, 1])
                    + b"".join(v.to_bytes(3, "little") for v in (width, height, 1))
                )
                stem.with_suffix(".astc").write_bytes(head + bytes(16 * blocks))
                data_astc = 16 * blocks
    meta = {
        "sequenceVersion": "1.2.2",
        "geometryType": 2 if mesh else 0,
        "textureMode": 2 if mesh else 0,
        "DDS": bool(mesh and dds),
        "ASTC": bool(mesh and astc),
        "hasUVs": mesh,
        "hasNormals": normals,
        "useCompression": compressed,
        "maxVertexCount": max(vertices),
        "maxIndiceCount": max(indices),
        "boundsCenter": dict(zip("xyz", centre.tolist(), strict=True)),
        "boundsSize": dict(zip("xyz", size.tolist(), strict=True)),
        "textureWidth": width,
        "textureHeight": height,
        "textureSizeDDS": data_dds,
        "textureSizeASTC": data_astc,
        "headerSizes": headers,
        "verticeCounts": vertices,
        "indiceCounts": indices,
    }
    (out / "sequence.json").write_text(json.dumps(meta))
    return meta
