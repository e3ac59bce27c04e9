"""``vvcast assets import`` (server/asset/importer.py): the demo figure exported in every kind a capture arrives
in (assets/export.py), imported back and compared with the source frames; then every kind of bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from assets.export import demo_frames, export, sample_points
from server.asset import AssetError, PointCloudVideo, VolumetricVideo, load
from server.asset.importer import ImportOptions, import_sequence
from server.cli import main
from server.protocol import frametag

N_FRAMES = 4
N_POINTS = 60_000


@pytest.fixture(scope="module")
def frames():
    return demo_frames(N_FRAMES)


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory, frames) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("sources")
    out = {}
    for kind in ("obj", "ply", "glb", "drc", "drc-video", "ply-colour", "points"):
        export(kind, root / kind, frames, points=N_POINTS)
        out[kind] = root / kind
    return out


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def _max_nearest(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance from a point of either set to the nearest point of the other."""
    return max(float(cKDTree(b).query(a)[0].max()), float(cKDTree(a).query(b)[0].max()))


@pytest.mark.parametrize("kind", ["obj", "ply", "glb", "drc", "drc-video"])
def test_textured_round_trip(kind: str, sources, frames, tmp_path: Path) -> None:
    summary = import_sequence(sources[kind], tmp_path / "out", ImportOptions(fps=24))
    assert summary.frames == N_FRAMES and summary.kind == "textured mesh"
    assert summary.elements[1] == len(frames[0].mesh.positions_m) and summary.triangles[1] == len(frames[0].mesh.faces)
    video = load(tmp_path / "out")
    assert isinstance(video, VolumetricVideo) and video.colour == "texture"
    assert (video.fps, video.frame_count, video.texture_size) == (24.0, N_FRAMES, (512, 512))
    # the source images: the PNGs, or for a Depthkit-like sequence the frames of its (4:2:0) texture video
    images = [f.texture for f in frames]
    if kind == "drc-video":
        import av

        with av.open(str(sources[kind] / "texture.mp4")) as c:
            images = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    reader = video.reader()
    try:
        for i, src in enumerate(frames):
            frame = reader.frame(i)
            # positions within Draco's quantisation (14 bits over the 1.8 m figure: 0.11 mm; twice for DRC/GLB)
            assert len(frame.mesh.faces) == len(src.mesh.faces)
            assert _max_nearest(frame.mesh.positions_m, src.mesh.positions_m) < 5e-4, i
            # mesh i with texture i: the atlas carries its source's tag, and looks like it
            assert frametag.decode(frame.texture) == i + 1
            assert _psnr(frame.texture, images[i]) >= 35.0, (i, _psnr(frame.texture, images[i]))
            # the texture still lands where it was painted: a face's centroid UV matches the source's there
            uv_mean = frame.mesh.uv.mean(axis=0)
            assert np.allclose(uv_mean, src.mesh.uv.mean(axis=0), atol=2e-3)
    finally:
        reader.close()
    # the winding survives the mirror: the first face's normal points the way the source's does (outwards)
    m = reader.video.reader().mesh(0)
    src = frames[0].mesh
    assert _outward_fraction(m.positions_m, m.faces) > 0.9 and _outward_fraction(src.positions_m, src.faces) > 0.9


def _outward_fraction(p: np.ndarray, f: np.ndarray) -> float:
    """Fraction of triangles whose normal (counter-clockwise rule) points away from the figure's body axis
    (the vertical line through each part's centre is close enough for the lathe parts: check the torso band)."""
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    n = np.cross(b - a, c - a)
    centre = (a + b + c) / 3
    band = (centre[:, 1] > 1.0) & (centre[:, 1] < 1.3) & (np.abs(centre[:, 0]) < 0.12)
    radial = centre[band] - np.array([0.0, 0.0, 0.0])
    radial[:, 1] = 0
    return float(((n[band] * radial).sum(axis=1) > 0).mean())


def test_vertex_colours_are_kept(sources, frames, tmp_path: Path) -> None:
    summary = import_sequence(sources["ply-colour"], tmp_path / "out", ImportOptions())
    assert summary.kind == "vertex-coloured mesh" and summary.atlas_size is None
    video = load(tmp_path / "out")
    assert isinstance(video, VolumetricVideo) and video.colour == "vertex" and video.texture_file is None
    assert not (tmp_path / "out" / "texture.mp4").exists()
    reader = video.reader()
    try:
        frame = reader.frame(2)
        assert frame.texture is None and frame.mesh.colours is not None
        # each imported vertex has its source vertex's colour (Draco may reorder: match by position)
        src = frames[2]
        h, w = src.texture.shape[:2]
        uv = src.mesh.uv
        expected = src.texture[
            ((1 - uv[:, 1]) * h).astype(int).clip(0, h - 1), (uv[:, 0] * w).astype(int).clip(0, w - 1)
        ]
        _, nearest = cKDTree(src.mesh.positions_m).query(frame.mesh.positions_m)
        agree = (np.abs(frame.mesh.colours.astype(int) - expected[nearest].astype(int)).max(axis=1) <= 2).mean()
        assert agree > 0.98, agree
    finally:
        reader.close()


def test_point_cloud_round_trip(sources, frames, tmp_path: Path) -> None:
    summary = import_sequence(sources["points"], tmp_path / "out", ImportOptions(fps=30))
    assert summary.kind == "point cloud" and summary.elements == (N_POINTS, N_POINTS, N_POINTS)
    assert summary.levels >= 3 and 2e-3 < summary.spacing_m < 2e-2
    video = load(tmp_path / "out")
    assert isinstance(video, PointCloudVideo) and video.frame_count == N_FRAMES
    reader = video.reader()
    try:
        for i in (0, 3):
            pts, col = sample_points(frames[i].mesh, frames[i].texture, N_POINTS, seed=i)
            frame = reader.frame(i)
            assert frame.count == N_POINTS and frame.levels == video.levels
            # 11-bit positions over the ~1.8 m cloud: 0.9 mm steps
            d, nearest = cKDTree(pts).query(frame.points.positions_m)
            assert d.max() < 1.5e-3
            assert (np.abs(frame.points.colours.astype(int) - col[nearest].astype(int)).max(axis=1) <= 1).mean() > 0.99
            # the levels nest, coarsest first: a prefix is an even subsample of the whole cloud
            coarse = reader.frame(i, 2)
            assert coarse.count == video.points_up_to(i, 2) < N_POINTS / 4
            assert np.array_equal(coarse.points.positions_m, frame.points.positions_m[: coarse.count])
            spread = cKDTree(coarse.points.positions_m).query(frame.points.positions_m)[0]
            assert np.percentile(spread, 99) < 2 * coarse.spacing_m, (np.percentile(spread, 99), coarse.spacing_m)
    finally:
        reader.close()


def test_frames_ordered_by_number_range_and_glob(tmp_path: Path, frames) -> None:
    src = tmp_path / "src"
    files = export("drc", src, frames)
    # rename to numbers that sort wrongly as text: 2, 10, 100, 1000
    for f, n in zip(files, (1000, 2, 100, 10), strict=True):
        f.rename(src / f"take_{n}.drc")
        f.with_suffix(".png").rename(src / f"take_{n}.png")
    order = {1000: 0, 2: 1, 100: 2, 10: 3}  # source frame index of each number
    import_sequence(str(src / "take_*.drc"), tmp_path / "all", ImportOptions())
    reader = load(tmp_path / "all").reader()
    try:
        tags = [frametag.decode(reader.frame(i).texture) for i in range(4)]
    finally:
        reader.close()
    assert tags == [order[n] + 1 for n in (2, 10, 100, 1000)]
    s = import_sequence(src, tmp_path / "part", ImportOptions(frames=(1, 3)))
    assert s.frames == 2
    reader = load(tmp_path / "part").reader()
    try:
        assert [frametag.decode(reader.frame(i).texture) for i in range(2)] == [order[10] + 1, order[100] + 1]
    finally:
        reader.close()


def test_textures_of_different_sizes_and_formats_share_one_atlas(tmp_path: Path, frames) -> None:
    src = tmp_path / "src"
    files = export("obj", src, frames)
    # frame 1: a 1024 JPEG, frame 2: a 256 DDS (DXT5), frame 3: a palette PNG; the MTL files name them
    for f, (size, suffix, kw) in zip(
        files[1:],
        ((1024, ".jpg", {"quality": 95}), (256, ".dds", {"pixel_format": "DXT5"}), (512, ".png", {})),
        strict=True,
    ):
        img = Image.open(f.with_suffix(".png")).resize((size, size), Image.Resampling.NEAREST)
        if suffix == ".dds":
            img = img.convert("RGBA")
        if f is files[3]:
            img = img.quantize(64)
        f.with_suffix(".png").unlink()
        img.save(f.with_suffix(suffix), **kw)
        mtl = f.with_suffix(".mtl")
        mtl.write_text(mtl.read_text().replace(".png", suffix))
    s = import_sequence(src, tmp_path / "out", ImportOptions())
    assert s.atlas_size == (512, 512)
    reader = load(tmp_path / "out").reader()
    try:
        for i in range(4):
            tex = reader.frame(i).texture
            assert tex.shape == (512, 512, 3)
            body = slice(16, None)  # below the tag rows, which a 256 px source smears
            assert _psnr(tex[body], frames[i].texture[body]) > 22.0, i
        assert frametag.decode(reader.frame(1).texture) == 2  # the 1024 JPEG, scaled down
    finally:
        reader.close()
    s = import_sequence(src, tmp_path / "small", ImportOptions(atlas_size=(256, 128)))
    assert load(tmp_path / "small").texture_size == (256, 128)


def test_cli_imports_with_a_summary(tmp_path: Path, sources, capsys) -> None:
    out = tmp_path / "cap"
    assert main(["assets", "import", str(sources["points"]), "--out", str(out), "--fps", "25"]) == 0
    text = capsys.readouterr().out
    assert "imported 4 frames (point cloud)" in text and "points per frame: 60,000" in text
    assert "Mbit/s" in text and "bytes per frame" in text
    assert main(["assets", "check", str(out)]) == 0
    assert "point cloud, 4 frames at 25 fps" in capsys.readouterr().out
    # an existing output is not overwritten without --force
    assert main(["assets", "import", str(sources["points"]), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["assets", "import", str(sources["obj"]), "--out", str(out), "--force", "--frames", "0:2"]) == 0
    assert load(out).frame_count == 2


# --- bad input: a clear error naming file and frame, and nothing left in --out ---


def _fails(src, out: Path, *fragments: str, **options) -> None:
    with pytest.raises(AssetError) as info:
        import_sequence(src, out, ImportOptions(**options))
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message
    assert not out.exists(), f"{out} was left behind"
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")], "staging left behind"


@pytest.fixture()
def copy(tmp_path: Path, sources):
    made: list[Path] = []

    def make(kind: str) -> Path:
        dst = tmp_path / f"src-{kind}-{len(made)}"
        made.append(dst)
        shutil.copytree(sources[kind], dst)
        return dst

    return make


def test_missing_texture(copy, tmp_path: Path) -> None:
    src = copy("obj")
    (src / "frame_0002.png").unlink()
    _fails(src, tmp_path / "out", "frame_0002.png", "frame 2", "texture image")


def test_unreadable_texture(copy, tmp_path: Path) -> None:
    src = copy("drc")
    data = (src / "frame_0001.png").read_bytes()
    (src / "frame_0001.png").write_bytes(data[: len(data) // 3])
    _fails(src, tmp_path / "out", "frame_0001.png", "frame 1", "unreadable")


def test_frame_of_another_kind(copy, tmp_path: Path, sources) -> None:
    src = copy("ply")
    shutil.copy(sources["points"] / "frame_0002.ply", src / "frame_0002.ply")
    _fails(src, tmp_path / "out", "frame_0002.ply", "frame 2", "a point cloud", "frame 0", "one kind")


def test_indices_out_of_range(copy, tmp_path: Path) -> None:
    src = copy("obj")
    obj = src / "frame_0003.obj"
    obj.write_text(obj.read_text() + "f 1/1 2/2 99999/3\n")
    _fails(src, tmp_path / "out", "frame_0003.obj", "frame 3", "vertex 99999")
    src = copy("ply-colour")
    data = bytearray((src / "frame_0001.ply").read_bytes())
    data[-4:] = (10**6).to_bytes(4, "little")  # the last face's last index
    (src / "frame_0001.ply").write_bytes(bytes(data))
    _fails(src, tmp_path / "out2", "frame_0001.ply", "frame 1", "vertex 1000000")


def test_non_finite_values(copy, tmp_path: Path) -> None:
    src = copy("obj")
    obj = src / "frame_0001.obj"
    obj.write_text(obj.read_text().replace("\nv ", "\nv nan ", 1).replace("v nan ", "v nan 0 0 #", 1))
    _fails(src, tmp_path / "out", "frame_0001.obj", "frame 1", "non-finite")


def test_empty_frame(copy, tmp_path: Path) -> None:
    src = copy("obj")
    (src / "frame_0002.obj").write_text("# nothing here\nmtllib frame_0002.mtl\n")
    _fails(src, tmp_path / "out", "frame_0002.obj", "frame 2", "empty")
    src = copy("points")
    head = b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
    (src / "frame_0000.ply").write_bytes(head + b"property float z\nend_header\n")
    _fails(src, tmp_path / "out2", "frame_0000.ply", "frame 0", "empty")


@pytest.mark.parametrize(("kind", "name"), [("ply", "frame_0001.ply"), ("obj", "frame_0001.obj"),
                                            ("glb", "frame_0001.glb"), ("drc", "frame_0001.drc")])  # fmt: skip
def test_unreadable_frame_file(kind: str, name: str, copy, tmp_path: Path) -> None:
    src = copy(kind)
    (src / name).write_bytes(b"\x00\x01garbage" * 50)
    _fails(src, tmp_path / "out", name, "frame 1")


def test_truncated_ply(copy, tmp_path: Path) -> None:
    src = copy("points")
    data = (src / "frame_0003.ply").read_bytes()
    (src / "frame_0003.ply").write_bytes(data[: len(data) - 1000])
    _fails(src, tmp_path / "out", "frame_0003.ply", "frame 3", "truncated")


def test_nothing_to_import(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "notes.txt").write_text("hi")
    _fails(tmp_path / "src", tmp_path / "out", "no frame files")
    _fails(str(tmp_path / "src" / "*.ply"), tmp_path / "out", "matches no files")


def test_a_failed_import_leaves_the_old_output(copy, tmp_path: Path) -> None:
    src = copy("drc")
    import_sequence(src, tmp_path / "out", ImportOptions())
    before = sorted(p.name for p in (tmp_path / "out").iterdir())
    (src / "frame_0003.drc").write_bytes(b"DRACO broken")
    with pytest.raises(AssetError, match="frame 3"):
        import_sequence(src, tmp_path / "out", ImportOptions(force=True))
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == before
    assert load(tmp_path / "out").frame_count == 4


def test_cli_error_has_no_traceback(copy, tmp_path: Path, capsys) -> None:
    src = copy("obj")
    (src / "frame_0001.png").unlink()
    assert main(["assets", "import", str(src), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    out = captured.err
    assert out.startswith("vvcast assets import: error:") and "frame_0001.png" in out and "Traceback" not in out
    assert captured.out == "" and len(out.splitlines()) == 1  # errors on stderr, no progress bar before them


def test_malformed_obj_lines(copy, tmp_path: Path) -> None:
    src = copy("obj")
    obj = src / "frame_0002.obj"
    obj.write_text(obj.read_text() + "f 1/1 2/x 3/3\n")
    _fails(src, tmp_path / "out", "frame_0002.obj", "frame 2", "bad face index")
    src = copy("obj")
    obj = src / "frame_0001.obj"
    obj.write_text(obj.read_text().replace("\nv ", "\nv 0.1 zero 0.3\nv ", 1))
    _fails(src, tmp_path / "out2", "frame_0001.obj", "frame 1", "'v' line")


def test_voxelised_ascii_point_cloud(tmp_path: Path) -> None:
    """The 8i voxelized bodies' layout: ASCII PLY, integer voxel coordinates declared float, uchar colours."""
    rng = np.random.default_rng(1)
    src = tmp_path / "src"
    src.mkdir()
    for i in range(2):
        q = rng.integers(0, 1024, (3000, 3))
        c = rng.integers(0, 256, (3000, 3))
        head = "ply\nformat ascii 1.0\nelement vertex 3000\n" + "".join(
            f"property {t} {n}\n" for t, n in [("float", "x"), ("float", "y"), ("float", "z")]
        )
        head += "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
        body = ("%d %d %d %d %d %d\n" * len(q)) % tuple(np.c_[q, c].ravel().tolist())
        (src / f"longdress_vox10_{1051 + i}.ply").write_text(head + body)
    s = import_sequence(src, tmp_path / "out", ImportOptions(scale=0.0018, recentre=True))
    assert s.kind == "point cloud" and s.elements[1] == 3000
    lo, hi = np.asarray(s.bounds_m[0]), np.asarray(s.bounds_m[1])
    assert abs(lo[1]) < 1e-3 and 1.7 < hi[1] < 1.9  # 1024 voxels of 1.8 mm, feet on y = 0


@pytest.mark.parametrize(
    ("option", "fragment"),
    [({"position_bits": 40}, "--position-bits 40"), ({"crf": 99}, "--crf 99"), ({"scale": 0.0}, "--scale"),
     ({"fps": -1.0}, "--fps"), ({"frames": (10, 20)}, "selects none")],
)  # fmt: skip
def test_bad_options(option: dict, fragment: str, sources, tmp_path: Path) -> None:
    _fails(sources["drc"], tmp_path / "out", fragment, **option)
