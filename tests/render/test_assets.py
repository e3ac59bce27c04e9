"""Asset loaders and the demo generator (no GL): formats, determinism, playback in step, bad files."""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import assets
from assets.demo import FRAME_COUNT, build
from assets.humanoid import posed_mesh
from server.asset import AssetError, TexturedMesh, VolumetricVideo, load
from server.asset.draco import encode_mesh
from server.asset.types import MeshFrame
from server.asset.volumetric import write_volumetric
from server.protocol import frametag


@pytest.fixture(scope="module")
def demo() -> Path:
    return assets.default_asset_path().parent


@pytest.fixture(scope="module")
def wave(demo: Path) -> VolumetricVideo:
    video = load(demo / "wave.json")
    assert isinstance(video, VolumetricVideo)
    return video


def _small_video(target: Path, n: int = 4, size: int = 64) -> VolumetricVideo:
    meshes, textures = [], []
    for i in range(n):
        m = posed_mesh(i / n)
        meshes.append(MeshFrame(m.positions_m.astype(np.float32), m.uv.astype(np.float32), m.faces))
        tex = np.full((size, size, 3), 40 * i, np.uint8)
        textures.append(tex)
    return write_volumetric(target, meshes, textures, fps=10)


@pytest.fixture()
def small(tmp_path: Path) -> Path:
    _small_video(tmp_path / "clip.json")
    return tmp_path


def test_demo_build_is_deterministic(tmp_path: Path, demo: Path) -> None:
    # a fresh build here must be byte-identical to the installed demo, built by another process
    # (scripts/install.sh or default_asset_path()); after changing the generator, run 'vvcast assets build'
    for f in build(tmp_path):
        installed = demo / f.name
        assert hashlib.sha256(f.read_bytes()).digest() == hashlib.sha256(installed.read_bytes()).digest(), (
            f"{f.name} differs from {installed}: the build is not deterministic, or the installed demo is stale"
        )


def test_demo_video_shape(wave: VolumetricVideo) -> None:
    video = wave
    assert (video.fps, video.frame_count, video.texture_size) == (30.0, 60, (512, 512))
    assert abs(video.duration_s - 2.0) < 1e-9
    mesh = video.reader().mesh(0)
    assert 20_000 <= len(mesh.faces) <= 40_000
    extent = mesh.positions_m.max(axis=0) - mesh.positions_m.min(axis=0)
    assert 1.6 < extent[1] < 1.9 and abs(mesh.positions_m[:, 1].min()) < 0.01


@pytest.mark.parametrize(("t_s", "index"), [(0.0, 0), (1 / 30, 1), (0.999, 29), (2.0, 0), (2.5, 15), (-1 / 30, 59)])
def test_index_at_loops_at_the_video_rate(wave: VolumetricVideo, t_s: float, index: int) -> None:
    assert wave.index_at(t_s) == index


def test_mesh_and_texture_stay_in_step_across_the_loop(wave: VolumetricVideo) -> None:
    video = wave
    reader = video.reader()
    direct = video.reader()
    try:
        for i in [*range(FRAME_COUNT), 0, 1, 2, 30, 31, 5]:
            frame = reader.frame(i)
            assert frame.index == i
            assert frametag.decode(frame.texture) == i + 1  # the atlas carries its own frame number
            assert np.array_equal(frame.mesh.positions_m, direct.mesh(i).positions_m)
    finally:
        reader.close()
        direct.close()


def test_static_drc_and_glb_hold_the_same_figure(demo: Path) -> None:
    drc, glb = load(demo / "figure.drc"), load(demo / "figure.glb")
    assert isinstance(drc, TexturedMesh) and isinstance(glb, TexturedMesh)
    assert len(drc.mesh.faces) == len(glb.mesh.faces)
    assert np.allclose(np.sort(drc.mesh.positions_m, axis=0), np.sort(glb.mesh.positions_m, axis=0), atol=2e-3)
    assert np.array_equal(drc.texture, glb.texture)
    data = (demo / "figure.glb").read_bytes()
    glb_json = json.loads(data[20 : 20 + struct.unpack("<I", data[12:16])[0]])
    assert "KHR_draco_mesh_compression" in glb_json["extensionsUsed"]


def _expect(path: Path, *fragments: str) -> None:
    with pytest.raises(AssetError) as info:
        load(path)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message


# --- bad volumetric videos: one test per fault ---


def test_missing_manifest(tmp_path: Path) -> None:
    _expect(tmp_path, "manifest.json", "manifest not found")


def test_manifest_not_json(small: Path) -> None:
    (small / "clip.json").write_text('{"format": "vvcast-volumetric",\n "fps": 30,,\n}')
    _expect(small / "clip.json", "clip.json", "not valid JSON", "line 2")


def test_manifest_wrong_format_and_version(small: Path) -> None:
    m = json.loads((small / "clip.json").read_text())
    (small / "clip.json").write_text(json.dumps(dict(m, format="other")))
    _expect(small / "clip.json", "format is 'other'")
    (small / "clip.json").write_text(json.dumps(dict(m, version=7)))
    _expect(small / "clip.json", "version 7")


def test_manifest_missing_field(small: Path) -> None:
    m = json.loads((small / "clip.json").read_text())
    del m["fps"]
    (small / "clip.json").write_text(json.dumps(m))
    _expect(small / "clip.json", "no 'fps' field")


def test_manifest_sizes_do_not_match_frame_count(small: Path) -> None:
    m = json.loads((small / "clip.json").read_text())
    m["frame_count"] = 5
    (small / "clip.json").write_text(json.dumps(m))
    _expect(small / "clip.json", "must list 5")


def test_missing_mesh_file(small: Path) -> None:
    (small / "clip.meshes.bin").unlink()
    _expect(small / "clip.json", "clip.meshes.bin", "not found")


def test_truncated_mesh_file(small: Path) -> None:
    data = (small / "clip.meshes.bin").read_bytes()
    (small / "clip.meshes.bin").write_bytes(data[:-100])
    _expect(small / "clip.json", "clip.meshes.bin", "truncated")


def test_corrupt_mesh_file_same_size(small: Path) -> None:
    data = bytearray((small / "clip.meshes.bin").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (small / "clip.meshes.bin").write_bytes(bytes(data))
    _expect(small / "clip.json", "clip.meshes.bin", "sha256")


def test_undecodable_mesh_without_checksum(small: Path) -> None:
    m = json.loads((small / "clip.json").read_text())
    del m["meshes"]["sha256"]
    (small / "clip.json").write_text(json.dumps(m))
    data = bytearray((small / "clip.meshes.bin").read_bytes())
    data[0:8] = b"NOTDRACO"
    (small / "clip.meshes.bin").write_bytes(bytes(data))
    _expect(small / "clip.json", "clip.meshes.bin", "mesh frame 0", "not a valid Draco mesh")


def test_missing_texture_video(small: Path) -> None:
    (small / "clip.texture.mp4").unlink()
    _expect(small / "clip.json", "clip.texture.mp4", "not found")


def test_truncated_texture_video(small: Path) -> None:
    data = (small / "clip.texture.mp4").read_bytes()
    (small / "clip.texture.mp4").write_bytes(data[: len(data) // 2])
    _expect(small / "clip.json", "clip.texture.mp4")


def test_texture_with_fewer_frames_than_meshes(tmp_path: Path) -> None:
    _small_video(tmp_path / "clip.json", n=4)
    _small_video(tmp_path / "short.json", n=3)
    shutil.copy(tmp_path / "short.texture.mp4", tmp_path / "clip.texture.mp4")
    _expect(tmp_path / "clip.json", "clip.texture.mp4", "has 3 texture frames but there are 4 meshes")


def test_texture_size_mismatch(small: Path) -> None:
    m = json.loads((small / "clip.json").read_text())
    m["texture"]["width"] = 128
    (small / "clip.json").write_text(json.dumps(m))
    _expect(small / "clip.json", "clip.texture.mp4", "64x64", "128x64")


def test_directory_layout_loads(tmp_path: Path) -> None:
    video = _small_video(tmp_path / "clip")
    assert (tmp_path / "clip" / "manifest.json").is_file()
    assert load(tmp_path / "clip").frame_count == video.frame_count == 4


# --- bad static meshes ---


@pytest.fixture()
def static_copy(tmp_path: Path, demo: Path) -> Path:
    for name in ("figure.drc", "figure.png", "figure.glb"):
        shutil.copy(demo / name, tmp_path / name)
    return tmp_path


def test_drc_without_texture(static_copy: Path) -> None:
    (static_copy / "figure.png").unlink()
    _expect(static_copy / "figure.drc", "figure.png", "not found")


def test_truncated_texture_image(static_copy: Path) -> None:
    data = (static_copy / "figure.png").read_bytes()
    (static_copy / "figure.png").write_bytes(data[: len(data) // 3])
    _expect(static_copy / "figure.drc", "figure.png", "not a readable image")


def test_corrupt_drc(static_copy: Path) -> None:
    data = (static_copy / "figure.drc").read_bytes()
    (static_copy / "figure.drc").write_bytes(data[:50])
    _expect(static_copy / "figure.drc", "figure.drc", "not a valid Draco mesh")


def test_drc_point_cloud_rejected(static_copy: Path) -> None:
    import DracoPy

    (static_copy / "figure.drc").write_bytes(DracoPy.encode(np.random.default_rng(0).random((100, 3))))
    _expect(static_copy / "figure.drc", "point cloud")


def test_drc_without_uvs_rejected(static_copy: Path) -> None:
    import DracoPy

    m = posed_mesh(0.0)
    (static_copy / "figure.drc").write_bytes(DracoPy.encode(m.positions_m, m.faces))
    _expect(static_copy / "figure.drc", "no TEX_COORD")


def test_missing_drc(tmp_path: Path) -> None:
    _expect(tmp_path / "nothing.drc", "nothing.drc", "not found")


def test_garbage_glb(static_copy: Path) -> None:
    (static_copy / "figure.glb").write_bytes(b"glTF" + b"\x00" * 40)
    _expect(static_copy / "figure.glb", "figure.glb")


def test_glb_without_texture(tmp_path: Path) -> None:
    import trimesh

    m = posed_mesh(0.0)
    (tmp_path / "plain.glb").write_bytes(
        trimesh.exchange.gltf.export_glb(trimesh.Scene(trimesh.Trimesh(m.positions_m, m.faces, process=False)))
    )
    _expect(tmp_path / "plain.glb", "plain.glb", "no texture coordinates or no base-colour texture")


def test_unknown_suffix(tmp_path: Path) -> None:
    (tmp_path / "x.obj").write_text("v 0 0 0\n")
    _expect(tmp_path / "x.obj", "x.obj", "unknown asset type '.obj'")


def test_encode_roundtrip_keeps_uvs() -> None:
    m = posed_mesh(0.3)
    frame = MeshFrame(m.positions_m.astype(np.float32), m.uv.astype(np.float32), m.faces)
    from server.asset.draco import decode_mesh

    back = decode_mesh(encode_mesh(frame), Path("mem.drc"))
    assert len(back.faces) == len(frame.faces)
    assert abs(back.uv.min() - frame.uv.min()) < 1e-3 and abs(back.uv.max() - frame.uv.max()) < 1e-3
    Image.fromarray(np.zeros((2, 2, 3), np.uint8))  # Pillow is the texture reader's library
