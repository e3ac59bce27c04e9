"""BuildingVolumes' Geometry Sequence Converter folders (server/asset/importers/buildingvolumes.py): written here in
the converter's shape, header quirks and all (buildingvolumes_kit.py), imported, loaded with the server's loader
and compared with what went in; then each disagreement between sequence.json and the files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from asset.buildingvolumes_kit import Frame, write_sequence
from assets.export import demo_frames, sample_points
from server.asset import AssetError, PointCloudVideo, VolumetricVideo, load
from server.asset.importer import ImportOptions, import_sequence
from server.asset.importers.ply import read_ply
from server.protocol import frametag

N_FRAMES = 3
N_POINTS = 13_533  # the converter's own point-cloud sample's first frame


@pytest.fixture(scope="module")
def demo():
    return demo_frames(N_FRAMES)


def _point_frames(demo) -> list[Frame]:
    out = []
    for i, f in enumerate(demo):
        p, c = sample_points(f.mesh, f.texture, N_POINTS + 7 * i, seed=i)
        n = p - p.mean(axis=0)
        out.append(Frame(p, colours=c, normals=n / np.linalg.norm(n, axis=1, keepdims=True)))
    return out


def _mesh_frames(demo) -> list[Frame]:
    return [Frame(f.mesh.positions_m, uv=f.mesh.uv, faces=f.mesh.faces, texture=f.texture) for f in demo]


def _max_nearest(a: np.ndarray, b: np.ndarray) -> float:
    return max(float(cKDTree(b).query(a)[0].max()), float(cKDTree(a).query(b)[0].max()))


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


@pytest.mark.parametrize("normals", [False, True])
def test_point_cloud_sequence(normals: bool, demo, tmp_path: Path) -> None:
    frames = _point_frames(demo)
    write_sequence(tmp_path / "bv", frames, normals=normals)
    first = (tmp_path / "bv" / "baked_object_000.ply").stat().st_size
    assert first == 260 + N_POINTS * (28 if normals else 16)  # as the converter's sample: 16 bytes a point
    summary = import_sequence(tmp_path / "bv", tmp_path / "out", ImportOptions(workers=1))
    assert summary.kind == "point cloud" and summary.frames == N_FRAMES and summary.notes == ()
    assert summary.elements == (N_POINTS, N_POINTS + 7, N_POINTS + 14)
    video = load(tmp_path / "out")
    assert isinstance(video, PointCloudVideo) and video.frame_count == N_FRAMES
    reader = video.reader()
    try:
        for i, src in enumerate(frames):
            got = reader.frame(i)
            # taken as stored: the converter has mirrored x into Unity's frame already (11-bit positions: ~1 mm)
            assert _max_nearest(got.points.positions_m, src.positions) < 1.5e-3
            mirrored = src.positions * [-1, 1, 1]
            assert _max_nearest(got.points.positions_m, mirrored) > 0.05  # the waving arm is on one side
            d, nearest = cKDTree(src.positions).query(got.points.positions_m)
            assert (
                np.abs(got.points.colours.astype(int) - src.colours[nearest].astype(int)).max(axis=1) <= 1
            ).mean() > 0.99
    finally:
        reader.close()


@pytest.mark.parametrize("compressed", [False, True])
def test_textured_mesh_sequence_with_dds_textures(compressed: bool, demo, tmp_path: Path) -> None:
    frames = _mesh_frames(demo)
    write_sequence(tmp_path / "bv", frames, compressed=compressed)
    summary = import_sequence(tmp_path / "bv", tmp_path / "out", ImportOptions(fps=25, workers=1))
    assert summary.kind == "textured mesh" and summary.atlas_size == (512, 512)
    assert summary.triangles[1] == len(demo[0].mesh.faces)
    video = load(tmp_path / "out")
    assert isinstance(video, VolumetricVideo) and video.frame_count == N_FRAMES and video.fps == 25.0
    reader = video.reader()
    # float32 positions: Draco's 14 bits (0.11 mm over the figure); float16 about the bounds: 0.4 mm more
    tolerance = 1e-3 if compressed else 5e-4
    try:
        for i, src in enumerate(demo):
            got = reader.frame(i)
            assert len(got.mesh.faces) == len(src.mesh.faces)
            assert _max_nearest(got.mesh.positions_m, src.mesh.positions_m) < tolerance
            # the frame's own texture (named apart from the frame, paired by number), top row first as DDS holds it
            dds = np.asarray(Image.open(tmp_path / "bv" / f"baked_texture_{i:03d}.dds").convert("RGB"))
            assert frametag.decode(got.texture) == i + 1
            assert _psnr(got.texture, dds) >= 35.0
            # the texture lands where it was painted: a vertex's UV is its source vertex's (but on the seams,
            # where two source vertices share a position)
            _, nearest = cKDTree(src.mesh.positions_m).query(got.mesh.positions_m)
            assert np.median(np.abs(got.mesh.uv - src.mesh.uv[nearest]).max(axis=1)) < 1e-3
            assert np.allclose(got.mesh.uv.mean(axis=0), src.mesh.uv.mean(axis=0), atol=2e-3)
        # triangles as stored: counter-clockwise from outside on the stored (Unity) coordinates
        m = reader.mesh(0)
        assert _outward_fraction(m.positions_m, m.faces) > 0.9
    finally:
        reader.close()


def _outward_fraction(p: np.ndarray, f: np.ndarray) -> float:
    """Fraction of the torso band's triangles whose counter-clockwise normal points away from the body axis."""
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    n, centre = np.cross(b - a, c - a), (a + b + c) / 3
    band = (centre[:, 1] > 1.0) & (centre[:, 1] < 1.3) & (np.abs(centre[:, 0]) < 0.12)
    radial = centre[band] * [1, 0, 1]
    return float(((n[band] * radial).sum(axis=1) > 0).mean())


def test_a_glob_of_the_folder_imports_it_too(demo, tmp_path: Path) -> None:
    write_sequence(tmp_path / "bv", _point_frames(demo)[:2])
    summary = import_sequence(str(tmp_path / "bv" / "*.ply"), tmp_path / "out", ImportOptions(frames=(1, None)))
    assert summary.frames == 1 and summary.elements[0] == N_POINTS + 7


def test_a_frame_alone_says_to_import_its_folder(demo, tmp_path: Path) -> None:
    write_sequence(tmp_path / "bv", _point_frames(demo)[:1])
    shutil.move(tmp_path / "bv" / "baked_object_000.ply", tmp_path / "frame_000.ply")
    with pytest.raises(AssetError) as info:
        read_ply(tmp_path / "frame_000.ply")
    message = str(info.value)
    assert "without the 'property' keyword" in message and "import its folder" in message
    assert "\n" not in message


# --- sequence.json and the files disagree: one line naming the file ---


@pytest.fixture(scope="module")
def written(demo, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bv")
    write_sequence(root / "points", _point_frames(demo)[:2])
    write_sequence(root / "mesh", _mesh_frames(demo)[:2])
    return {"points": root / "points", "mesh": root / "mesh"}


@pytest.fixture()
def copy(written, tmp_path: Path):
    def make(kind: str) -> Path:
        dst = tmp_path / f"src-{kind}"
        shutil.copytree(written[kind], dst)
        return dst

    return make


def _fails(src: Path, out: Path, *fragments: str) -> str:
    with pytest.raises(AssetError) as info:
        import_sequence(src, out, ImportOptions(workers=1))
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message
    assert "\n" not in message and not out.exists()
    return message


def _edit_meta(folder: Path, **changes) -> None:
    meta = json.loads((folder / "sequence.json").read_text())
    meta.update(changes)
    (folder / "sequence.json").write_text(json.dumps(meta))


def test_a_file_of_another_size(copy, tmp_path: Path) -> None:
    src = copy("points")
    ply = src / "baked_object_001.ply"
    ply.write_bytes(ply.read_bytes()[:-16])
    _fails(src, tmp_path / "out", "baked_object_001.ply: frame 1:", "sequence.json says", "16 bytes: position, RGBA")


def test_normals_the_files_do_not_hold(copy, tmp_path: Path) -> None:
    src = copy("points")
    _edit_meta(src, hasNormals=True)
    _fails(src, tmp_path / "out", "baked_object_000.ply", "28 bytes: position, normal, RGBA")


def test_a_header_of_another_conversion(copy, tmp_path: Path) -> None:
    src = copy("mesh")
    meta = json.loads((src / "sequence.json").read_text())
    _edit_meta(src, headerSizes=[meta["headerSizes"][0], meta["headerSizes"][1] + 2])
    _fails(src, tmp_path / "out", "baked_object_001.ply: frame 1: its header", "another conversion")


def test_a_missing_frame_file(copy, tmp_path: Path) -> None:
    src = copy("points")
    (src / "baked_object_001.ply").unlink()
    _fails(src, tmp_path / "out", "sequence.json: describes 2 frames", "holds 1 .ply files")


def test_a_texture_of_another_size(copy, tmp_path: Path) -> None:
    src = copy("mesh")
    Image.fromarray(np.zeros((256, 256, 3), np.uint8)).save(src / "baked_texture_001.dds", "DDS", pixel_format="DXT1")
    _fails(src, tmp_path / "out", "baked_texture_001.dds: frame 1:", "one size and format")


def test_a_texture_that_cannot_be_decoded(copy, tmp_path: Path) -> None:
    src = copy("mesh")
    dds = src / "baked_texture_000.dds"
    data = bytearray(dds.read_bytes())
    data[84:88] = b"ZZZZ"  # an unknown compression FourCC, the size unchanged
    dds.write_bytes(bytes(data))
    _fails(src, tmp_path / "out", "baked_texture_000.dds", "texture image unreadable")


def test_astc_textures_only(copy, tmp_path: Path) -> None:
    src = copy("mesh")
    for p in src.glob("*.dds"):
        p.unlink()
    _fails(src, tmp_path / "out", "ASTC only", "DDS textures ticked")


def test_an_untextured_mesh_sequence(copy, tmp_path: Path) -> None:
    src = copy("mesh")
    _edit_meta(src, geometryType=1, hasUVs=False)
    _fails(src, tmp_path / "out", "sequence.json: an untextured mesh sequence", "convert the source with its textures")


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"hasUVs": "yes"}, "'hasUVs' is 'yes'"),
        ({"verticeCounts": [1, -2]}, "'verticeCounts' holds something other than counts"),
        ({"geometryType": 7}, "geometryType 7 is none of"),
        ({"boundsCenter": {"x": 0, "y": 0}}, "'boundsCenter' is not three numbers"),
    ],
)
def test_a_malformed_sequence_json(change: dict, fragment: str, copy, tmp_path: Path) -> None:
    src = copy("points")
    _edit_meta(src, **change)
    _fails(src, tmp_path / "out", "sequence.json:", fragment)


def test_sequence_json_that_is_not_json(copy, tmp_path: Path) -> None:
    src = copy("points")
    (src / "sequence.json").write_text('{"geometryType": 0,')
    _fails(src, tmp_path / "out", "sequence.json: not JSON")


def test_bounds_the_frames_reach_outside_are_a_note(copy, tmp_path: Path) -> None:
    src = copy("points")
    _edit_meta(src, boundsCenter={"x": 5.0, "y": 0.0, "z": 0.0}, boundsSize=[0.1, 0.1, 0.1])  # lists: read too
    summary = import_sequence(src, tmp_path / "out", ImportOptions(workers=1))
    assert len(summary.notes) == 1 and "outside sequence.json's bounds" in summary.notes[0]
    assert any("note: the frames reach outside" in line for line in summary.lines())


def test_an_older_converters_sequence_json(copy, tmp_path: Path) -> None:
    """Before 1.2.0: no hasNormals (no normals), no version, no compression, the box as maxBounds (max x y z then
    min x y z)."""
    src = copy("points")
    meta = json.loads((src / "sequence.json").read_text())
    for name in ("sequenceVersion", "hasNormals", "useCompression", "boundsCenter", "boundsSize"):
        del meta[name]
    meta["maxBounds"] = [1.0, 2.0, 1.0, -1.0, -0.1, -1.0]
    (src / "sequence.json").write_text(json.dumps(meta))
    summary = import_sequence(src, tmp_path / "out", ImportOptions(workers=1))
    assert summary.kind == "point cloud" and summary.frames == 2 and summary.notes == ()


def test_another_tools_sequence_json_is_left_alone(tmp_path: Path) -> None:
    p = np.random.default_rng(1).uniform(-0.5, 0.5, size=(500, 3)).astype("<f4")
    src = tmp_path / "scan"
    src.mkdir()
    head = "ply\nformat binary_little_endian 1.0\nelement vertex 500\nproperty float x\nproperty float y\n"
    head += "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    rec = np.zeros(500, [("p", "<f4", (3,)), ("c", "u1", (3,))])
    rec["p"], rec["c"] = p, 90
    (src / "f_1.ply").write_bytes(head.encode() + rec.tobytes())
    (src / "sequence.json").write_text(json.dumps({"name": "my scan", "fps": 30}))
    assert import_sequence(src, tmp_path / "out", ImportOptions(workers=1)).kind == "point cloud"


def test_the_command_line_imports_a_folder(written, tmp_path: Path, capsys) -> None:
    from server.cli import main

    assert main(["assets", "import", str(written["mesh"]), "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert "imported 2 frames (textured mesh)" in captured.out + captured.err
    assert main(["assets", "check", str(tmp_path / "out")]) == 0


def test_a_folder_converted_without_texture_compression_uses_its_images(copy, demo, tmp_path: Path) -> None:
    src = copy("mesh")
    for p in [*src.glob("*.dds"), *src.glob("*.astc")]:
        p.unlink()
    for i in range(2):
        Image.fromarray(demo[i].texture).save(src / f"baked_texture_{i:03d}.png")
    _edit_meta(src, DDS=False, ASTC=False, textureSizeDDS=0, textureSizeASTC=0)
    import_sequence(src, tmp_path / "out", ImportOptions(workers=1))
    reader = load(tmp_path / "out").reader()
    try:
        assert [frametag.decode(reader.frame(i).texture) for i in range(2)] == [1, 2]
    finally:
        reader.close()
    (src / "baked_texture_001.png").unlink()
    _fails(src, tmp_path / "out2", "without its textures (.dds files, or 2 images)")
