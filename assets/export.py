"""The demo figure exported as the sequences a volumetric capture arrives in, for the importer's tests and
benchmarks (docs/assets.md, "Importing a capture"): one file per frame, in each format's usual frame
(right-handed, +y up: the Unity frame mirrored in z, triangles reversed), the way MeshLab, Blender, Open3D and
trimesh write them:

- ``obj``: ``frame_NNNN.obj`` + ``.mtl`` (``map_Kd``) + ``.png``;
- ``ply``: binary ``frame_NNNN.ply`` with per-vertex ``s t`` and ``comment TextureFile frame_NNNN.png``;
- ``glb``: ``frame_NNNN.glb`` with KHR_draco_mesh_compression and the texture embedded;
- ``drc``: ``frame_NNNN.drc`` + ``frame_NNNN.png``;
- ``drc-video``: ``mesh-fNNNNN.drc`` + one ``texture.mp4`` atlas video (Depthkit's layout);
- ``ply-colour``: binary PLY meshes with vertex colours and no texture;
- ``points``: binary PLY point clouds (x y z, red green blue) sampled from the figure's surface.

Every atlas carries the frame tag ``index + 1`` in its top rows (docs/frametag.md), so a test can check that mesh i
stays with texture i through an import.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from assets.atlas import atlas_for_frame, base_atlas
from assets.demo import FRAME_COUNT
from assets.humanoid import posed_mesh, rest_parts
from server.asset.draco import encode_mesh
from server.asset.glb import write_glb
from server.asset.types import MeshFrame
from server.asset.volumetric import AtlasEncoder

KINDS = ("obj", "ply", "glb", "drc", "drc-video", "ply-colour", "points")


@dataclass(frozen=True)
class DemoFrame:
    """Frame ``index`` of the demo in the Unity frame, with its atlas (tagged ``index + 1``)."""

    index: int
    mesh: MeshFrame
    texture: np.ndarray


def demo_frames(
    count: int, subdivide: int = 0, texture_px: int = 512, grain: bool = False, start: int = 0
) -> list[DemoFrame]:
    """Frames ``start`` .. ``start + count - 1`` of the waving figure (the demo's 60-frame cycle); ``subdivide``
    midpoint subdivisions (each x4 triangles: 1 gives 92k); atlases scaled to ``texture_px`` (with ``grain``,
    photo-like noise)."""
    parts, base = rest_parts(), base_atlas()
    noise = None
    if grain:
        rng = np.random.default_rng(17)
        noise = rng.normal(0.0, 12.0, size=(texture_px, texture_px, 1)).astype(np.float32)
    out = []
    for i in range(start, start + count):
        m = posed_mesh((i % FRAME_COUNT) / FRAME_COUNT, parts)
        pos, uv, faces = m.positions_m, m.uv, m.faces
        for _ in range(subdivide):
            pos, uv, faces = _subdivide(pos, uv, faces)
        tex = atlas_for_frame(i, FRAME_COUNT, base)
        if texture_px != tex.shape[0]:
            tex = np.asarray(Image.fromarray(tex).resize((texture_px, texture_px), Image.Resampling.NEAREST))
            if noise is not None:
                tex = np.clip(tex.astype(np.float32) + np.roll(noise, 7 * i, axis=1), 0, 255).astype(np.uint8)
            from server.protocol import frametag

            tex = np.ascontiguousarray(tex)
            frametag.stamp(tex, i + 1)
        out.append(DemoFrame(i, MeshFrame(pos.astype(np.float32), uv.astype(np.float32), faces), tex))
    return out


def _subdivide(pos: np.ndarray, uv: np.ndarray, faces: np.ndarray):
    import trimesh

    attrs = np.concatenate([pos, uv], axis=1)
    v, f = trimesh.remesh.subdivide(attrs, faces)
    return v[:, :3], v[:, 3:5], f.astype(np.uint32)


def to_right_handed(mesh: MeshFrame) -> tuple[np.ndarray, np.ndarray]:
    """(positions, faces) in the right-handed y-up frame the tools write: z mirrored, triangles reversed."""
    return mesh.positions_m * np.array([1.0, 1.0, -1.0], np.float32), mesh.faces[:, ::-1].copy()


def write_obj(path: Path, mesh: MeshFrame, texture: np.ndarray) -> None:
    pos, faces = to_right_handed(mesh)
    image = path.with_suffix(".png")
    Image.fromarray(texture).save(image, compress_level=1)
    path.with_suffix(".mtl").write_text(f"newmtl skin\nKd 1 1 1\nmap_Kd {image.name}\n")
    f1 = faces.astype(np.int64) + 1
    with path.open("w") as out:
        out.write(f"# the vvcast demo figure\nmtllib {path.with_suffix('.mtl').name}\no figure\n")
        out.write(("v %.6f %.6f %.6f\n" * len(pos)) % tuple(pos.ravel().tolist()))
        out.write(("vt %.6f %.6f\n" * len(mesh.uv)) % tuple(mesh.uv.ravel().tolist()))
        out.write("usemtl skin\n")
        out.write(("f %d/%d %d/%d %d/%d\n" * len(f1)) % tuple(np.repeat(f1, 2, axis=1).ravel().tolist()))


def write_ply(
    path: Path,
    positions: np.ndarray,
    faces: np.ndarray | None = None,
    uv: np.ndarray | None = None,
    colours: np.ndarray | None = None,
    texture_file: str | None = None,
) -> None:
    """Binary little-endian PLY (per-vertex ``s t`` and ``red green blue`` as Blender and Open3D write them)."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if uv is not None:
        fields += [("s", "<f4"), ("t", "<f4")]
    if colours is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vert = np.empty(len(positions), dtype=fields)
    vert["x"], vert["y"], vert["z"] = positions[:, 0], positions[:, 1], positions[:, 2]
    if uv is not None:
        vert["s"], vert["t"] = uv[:, 0], uv[:, 1]
    if colours is not None:
        vert["red"], vert["green"], vert["blue"] = colours[:, 0], colours[:, 1], colours[:, 2]
    names = {"<f4": "float", "u1": "uchar"}
    head = ["ply", "format binary_little_endian 1.0", "comment the vvcast demo figure"]
    if texture_file:
        head.append(f"comment TextureFile {texture_file}")
    head.append(f"element vertex {len(positions)}")
    head += [f"property {names[t]} {n}" for n, t in fields]
    body = vert.tobytes()
    if faces is not None:
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
        rec = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
        rec["n"], rec["v"] = 3, faces
        body += rec.tobytes()
    head.append("end_header")
    path.write_bytes(("\n".join(head) + "\n").encode("ascii") + body)


def sample_points(mesh: MeshFrame, texture: np.ndarray, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``count`` points on the mesh's surface (uniform by area; Unity frame) and their texture colours."""
    rng = np.random.default_rng(seed)
    p, f = mesh.positions_m.astype(np.float64), mesh.faces
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    tri = rng.choice(len(f), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    pts = (w[:, :, None] * p[f[tri]]).sum(axis=1)
    uv = (w[:, :, None] * mesh.uv[f[tri]].astype(np.float64)).sum(axis=1)
    h, wid = texture.shape[:2]
    col = texture[
        np.clip(((1 - uv[:, 1]) * h).astype(int), 0, h - 1), np.clip((uv[:, 0] * wid).astype(int), 0, wid - 1)
    ]
    return pts.astype(np.float32), np.ascontiguousarray(col, dtype=np.uint8)


def export(kind: str, out: Path, frames: list[DemoFrame], points: int = 200_000) -> list[Path]:
    """Write ``frames`` as a ``kind`` sequence (one of KINDS) into ``out``; returns the frame files."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}: one of {', '.join(KINDS)}")
    out.mkdir(parents=True, exist_ok=True)
    files = []
    video = None
    for fr in frames:
        name = out / f"frame_{fr.index:04d}"
        pos, faces = to_right_handed(fr.mesh)
        if kind == "obj":
            write_obj(name.with_suffix(".obj"), fr.mesh, fr.texture)
            files.append(name.with_suffix(".obj"))
        elif kind == "ply":
            Image.fromarray(fr.texture).save(name.with_suffix(".png"), compress_level=1)
            write_ply(name.with_suffix(".ply"), pos, faces, uv=fr.mesh.uv, texture_file=name.with_suffix(".png").name)
            files.append(name.with_suffix(".ply"))
        elif kind == "glb":
            write_glb(name.with_suffix(".glb"), fr.mesh, fr.texture)  # glTF: written right-handed by write_glb
            files.append(name.with_suffix(".glb"))
        elif kind == "drc":
            rh = MeshFrame(pos, fr.mesh.uv, faces)
            name.with_suffix(".drc").write_bytes(encode_mesh(rh, compression_level=1))
            Image.fromarray(fr.texture).save(name.with_suffix(".png"), compress_level=1)
            files.append(name.with_suffix(".drc"))
        elif kind == "drc-video":
            drc = out / f"mesh-f{fr.index + 1:05d}.drc"
            drc.write_bytes(encode_mesh(MeshFrame(pos, fr.mesh.uv, faces), compression_level=1))
            if video is None:
                h, w = fr.texture.shape[:2]
                video = AtlasEncoder(out / "texture.mp4", w, h, 30, crf=12, preset="veryfast")
            video.add(fr.texture)
            files.append(drc)
        elif kind == "ply-colour":
            colours = _vertex_colours(fr.mesh, fr.texture)
            write_ply(name.with_suffix(".ply"), pos, faces, colours=colours)
            files.append(name.with_suffix(".ply"))
        else:
            pts, col = sample_points(fr.mesh, fr.texture, points, seed=fr.index)
            write_ply(name.with_suffix(".ply"), pts * np.array([1, 1, -1], np.float32), colours=col)
            files.append(name.with_suffix(".ply"))
    if video is not None:
        video.close()
    return files


def _vertex_colours(mesh: MeshFrame, texture: np.ndarray) -> np.ndarray:
    h, w = texture.shape[:2]
    uv = mesh.uv
    return texture[np.clip(((1 - uv[:, 1]) * h).astype(int), 0, h - 1), np.clip((uv[:, 0] * w).astype(int), 0, w - 1)]
