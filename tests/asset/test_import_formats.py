"""The other files users bring (server/asset/importers/): PLY as Open3D, MeshLab, CloudCompare and PDAL write it
(double positions; 16-bit, float or double colours; property lines without the keyword), OBJ and MeshLab PLY
frames whose materials use several textures (packed into one), and a one-line refusal, saying what to do, for
what cannot be imported."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from server.asset import AssetError, PointCloudVideo, VolumetricVideo, load
from server.asset.importer import ImportOptions, import_sequence
from server.asset.importers.ply import read_ply

RNG = np.random.default_rng(7)
N = 4000

_NAMES = {"f4": "float", "f8": "double", "u1": "uchar", "u2": "ushort", "i4": "int", "u4": "uint"}


def _write_ply(path: Path, columns: dict[str, np.ndarray], keyword: bool = True, ascii_: bool = False) -> None:
    """A vertex-only PLY with the given columns (name -> 1-D array, written in its dtype)."""
    head = ["ply", "format ascii 1.0" if ascii_ else "format binary_little_endian 1.0", f"element vertex {N}"]
    head += [("property " if keyword else "") + f"{_NAMES[a.dtype.str[1:]]} {n}" for n, a in columns.items()]
    head.append("end_header")
    rec = np.empty(N, dtype=[(n, "<" + a.dtype.str[1:]) for n, a in columns.items()])
    for n, a in columns.items():
        rec[n] = a
    if ascii_:
        body = "\n".join(" ".join(repr(v.item()) for v in row) for row in rec).encode() + b"\n"
    else:
        body = rec.tobytes()
    path.write_bytes(("\n".join(head) + "\n").encode() + body)


def _cloud() -> tuple[np.ndarray, np.ndarray]:
    """A 1.7 m tall cloud (metres) and its RGB colours (uint8)."""
    p = RNG.uniform([-0.3, 0.0, -0.2], [0.3, 1.7, 0.2], size=(N, 3))
    return p, RNG.integers(0, 256, size=(N, 3), dtype=np.uint8)


def _xyz(p: np.ndarray, dtype: str) -> dict[str, np.ndarray]:
    return {a: p[:, i].astype(dtype) for i, a in enumerate("xyz")}


@pytest.mark.parametrize(
    ("tool", "encode", "tolerance"),
    [
        ("Open3D (double positions, uchar colours)", lambda c: c.astype("u1"), 0),
        ("PDAL / CloudCompare from LAS (ushort colours)", lambda c: c.astype("u2") * 257, 0),
        ("float colours 0..1", lambda c: (c / 255.0).astype("f4"), 0),
        ("double colours 0..1", lambda c: (c / 255.0).astype("f8"), 0),
    ],
)
def test_point_cloud_ply_colours(tool: str, encode, tolerance: int, tmp_path: Path) -> None:
    p, c = _cloud()
    columns = _xyz(p, "f8" if "double" in tool or "Open3D" in tool else "f4")
    columns |= {name: encode(c[:, i]) for i, name in enumerate(("red", "green", "blue"))}
    _write_ply(tmp_path / "scan_0001.ply", columns)
    frame = read_ply(tmp_path / "scan_0001.ply")
    assert frame.kind == "point cloud"
    assert np.abs(frame.colours.astype(int) - c).max() <= tolerance, tool
    assert np.allclose(frame.positions, p, atol=1e-6)


def test_property_lines_without_the_keyword_where_the_sizes_agree(tmp_path: Path) -> None:
    p, c = _cloud()
    columns = _xyz(p, "f4") | {n: c[:, i] for i, n in enumerate(("red", "green", "blue"))}
    for ascii_ in (False, True):
        path = tmp_path / f"bare_{int(ascii_)}.ply"
        _write_ply(path, columns, keyword=False, ascii_=ascii_)
        frame = read_ply(path)
        assert np.array_equal(frame.colours, c) and np.allclose(frame.positions, p, atol=1e-6)
    # the same header over data without the colours: the sizes disagree, one line says so
    _write_ply(tmp_path / "short.ply", _xyz(p, "f4"), keyword=False)
    data = (tmp_path / "short.ply").read_bytes().replace(b"float z\n", b"float z\nuchar red\nuchar green\nuchar blue\n")
    (tmp_path / "short.ply").write_bytes(data)
    with pytest.raises(AssetError) as info:
        read_ply(tmp_path / "short.ply")
    assert "without the 'property' keyword" in str(info.value) and "do not agree" in str(info.value)


def test_a_point_cloud_without_colours_says_what_to_do(tmp_path: Path) -> None:
    p, _ = _cloud()
    _write_ply(tmp_path / "scan_0001.ply", _xyz(p, "f8"))
    with pytest.raises(AssetError) as info:
        import_sequence(tmp_path / "scan_0001.ply", tmp_path / "out")
    message = str(info.value)
    assert "without per-point colours" in message and "colour it first" in message and "\n" not in message


def test_an_imported_16_bit_cloud_loads(tmp_path: Path) -> None:
    p, c = _cloud()
    (tmp_path / "src").mkdir()
    for i in range(2):
        colours = {n: c[:, k].astype("u2") * 257 for k, n in enumerate(("red", "green", "blue"))}
        _write_ply(tmp_path / "src" / f"f{i}.ply", _xyz(p + [0.01 * i, 0, 0], "f8") | colours)
    import_sequence(tmp_path / "src", tmp_path / "out", ImportOptions(workers=1))
    video = load(tmp_path / "out")
    assert isinstance(video, PointCloudVideo) and video.frame_count == 2
    reader = video.reader()
    try:
        got = reader.frame(1)
    finally:
        reader.close()
    # right-handed y-up by default: mirrored in z into the Unity frame; 11-bit positions over 1.7 m
    d, nearest = cKDTree((p + [0.01, 0, 0]) * [1, 1, -1]).query(got.points.positions_m)
    assert got.count == N and d.max() < 1.5e-3
    assert np.abs(got.points.colours.astype(int) - c[nearest].astype(int)).max() <= 1


# --- several textures in one frame: packed into one ---

QUAD = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
QUAD_UV = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)


def _textures(root: Path) -> tuple[np.ndarray, np.ndarray]:
    a = np.zeros((64, 64, 3), np.uint8)
    a[..., 0] = np.linspace(0, 255, 64, dtype=np.uint8)[None, :]  # red grows to the right
    b = np.zeros((32, 48, 3), np.uint8)
    b[..., 1] = np.linspace(255, 0, 32, dtype=np.uint8)[:, None]  # green fades downwards
    Image.fromarray(a).save(root / "skin.png")
    Image.fromarray(b).save(root / "cloth.jpg", quality=98)
    return a, b


def _texel(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    return img[((1 - uv[:, 1]) * h).astype(int).clip(0, h - 1), (uv[:, 0] * w).astype(int).clip(0, w - 1)]


def _write_obj(root: Path, name: str, repeat: float = 1.0) -> None:
    root.mkdir(exist_ok=True)
    (root / "mats.mtl").write_text(
        "newmtl skin\nKd 1 1 1\nmap_Kd skin.png\n\nnewmtl cloth\nmap_Kd -s 1 1 1 cloth.jpg\n\nnewmtl paint\nKd 1 0 0\n"
    )
    lines = ["mtllib mats.mtl"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for q in (0, 2) for x, y, z in QUAD + [q, 0, 0]]
    lines += ["v 4 0 0", "v 5 0 0", "v 4.5 1 0"]
    lines += [f"vt {u * repeat} {v}" for u, v in QUAD_UV]
    lines += ["usemtl skin", "f 1/1 2/2 3/3 4/4", "usemtl cloth", "f 5/1 6/2 7/3", "f 5/1 7/3 8/4"]
    lines += ["usemtl paint", "f 9 10 11"]
    (root / name).write_text("\n".join(lines) + "\n")


def _centroid_texels(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each imported triangle's centroid (x, y) and the imported texture's texel at its centroid's UV."""
    video = load(out)
    assert isinstance(video, VolumetricVideo) and video.colour == "texture"
    reader = video.reader()
    try:
        frame = reader.frame(0)
    finally:
        reader.close()
    f = frame.mesh.faces
    centre = frame.mesh.positions_m[f].mean(axis=1)
    return centre[:, 0], centre[:, 1], _texel(frame.texture, frame.mesh.uv[f].mean(axis=1)).astype(int)


def _check_part(x, y, got, lo: float, source: np.ndarray) -> None:
    """The triangles over x in lo..lo+1 show ``source`` where their own UVs (x - lo, y) put it."""
    part = (x > lo) & (x < lo + 1)
    assert part.sum() == 2
    expected = _texel(source, np.stack([x[part] - lo, y[part]], axis=1)).astype(int)
    assert np.abs(got[part] - expected).max() <= 12, (got[part], expected)


def test_an_obj_with_several_materials_is_packed_into_one_texture(tmp_path: Path) -> None:
    src = tmp_path / "src"
    _write_obj(src, "frame_001.obj")
    a, b = _textures(src)
    summary = import_sequence(src, tmp_path / "out", ImportOptions(handedness="left", workers=1))
    assert summary.kind == "textured mesh" and summary.triangles[1] == 5
    x, y, got = _centroid_texels(tmp_path / "out")
    _check_part(x, y, got, 0, a)
    _check_part(x, y, got, 2, b)
    paint = x > 4  # the material with a colour and no image
    assert paint.sum() == 1 and np.abs(got[paint] - [255, 0, 0]).max() <= 12


def test_a_meshlab_ply_with_several_textures_is_packed_into_one(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    a, b = _textures(src)
    p = np.concatenate([QUAD, QUAD + [2, 0, 0]]).astype("<f4")
    head = [
        "ply",
        "format binary_little_endian 1.0",
        "comment TextureFile skin.png",
        "comment TextureFile cloth.jpg",
        "element vertex 8",
        "property float x",
        "property float y",
        "property float z",
        "element face 3",
        "property list uchar int vertex_indices",
        "property list uchar float texcoord",
        "property int texnumber",
    ]
    body = p.tobytes()
    for corners, number in (([0, 1, 2, 3], 0), ([4, 5, 6], 1), ([4, 6, 7], 1)):
        body += bytes([len(corners)]) + np.asarray(corners, "<i4").tobytes()
        body += bytes([2 * len(corners)]) + QUAD_UV[[c % 4 for c in corners]].astype("<f4").tobytes()
        body += np.asarray([number], "<i4").tobytes()
    (src / "frame_001.ply").write_bytes(("\n".join([*head, "end_header"]) + "\n").encode() + body)
    summary = import_sequence(src, tmp_path / "out", ImportOptions(handedness="left", workers=1))
    assert summary.triangles[1] == 4
    x, y, got = _centroid_texels(tmp_path / "out")
    _check_part(x, y, got, 0, a)
    _check_part(x, y, got, 2, b)


def test_a_repeating_texture_among_several_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "src"
    _write_obj(src, "frame_001.obj", repeat=3.0)
    _textures(src)
    with pytest.raises(AssetError) as info:
        import_sequence(src, tmp_path / "out", ImportOptions(workers=1))
    message = str(info.value)
    assert "material 'skin' repeats its texture" in message and "bake them into one texture" in message
    assert "\n" not in message


def test_several_textures_but_no_material_named_by_the_faces(tmp_path: Path) -> None:
    src = tmp_path / "src"
    _write_obj(src, "frame_001.obj")
    _textures(src)
    obj = src / "frame_001.obj"
    obj.write_text("\n".join(ln for ln in obj.read_text().splitlines() if not ln.startswith("usemtl")) + "\n")
    with pytest.raises(AssetError) as info:
        import_sequence(src, tmp_path / "out", ImportOptions(workers=1))
    assert "no face names a material (usemtl)" in str(info.value)


def test_a_glb_whose_meshes_use_several_textures_is_packed_into_one(tmp_path: Path) -> None:
    import trimesh

    src = tmp_path / "src"
    src.mkdir()
    a, b = _textures(src)
    scene = trimesh.Scene()
    quad_faces = np.array([[0, 1, 2], [0, 2, 3]])
    for lo, img in ((0, a), (2, b)):
        material = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(img))
        visual = trimesh.visual.TextureVisuals(uv=QUAD_UV, material=material)
        scene.add_geometry(trimesh.Trimesh(QUAD + [lo, 0, 0], quad_faces, visual=visual, process=False))
    scene.export(src / "frame_001.glb")
    summary = import_sequence(src, tmp_path / "out", ImportOptions(workers=1))
    assert summary.kind == "textured mesh" and summary.triangles[1] == 4
    x, y, got = _centroid_texels(tmp_path / "out")  # glTF: mirrored in z only, so x and y are as written
    _check_part(x, y, got, 0, a)
    _check_part(x, y, got, 2, b)
