"""Render checks of imported captures on ONE backend (VVCAST_TEST_BACKEND), run in their own process by
test_import_render.py: point splats cover the figure without holes, vertex colours, an imported textured
sequence renders like the demo it came from."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from asset.buildingvolumes_kit import Frame, write_sequence
from scipy.ndimage import binary_dilation, binary_erosion

import assets
from assets import atlas
from assets.export import demo_frames, export
from predictor.pose import Pose
from server.asset.importer import ImportOptions, import_sequence
from server.render.renderer import Renderer
from server.render.view import View

BACKEND = os.environ.get("VVCAST_TEST_BACKEND", "egl")
VIEW = View.mono(640, 480)


def head_at(distance_m: float) -> Pose:
    """A head at eye height, ``distance_m`` in front of the figure (which stands at z = 2 m)."""
    return Pose(0.0, [0.0, 1.6, 2.0 - distance_m], [0, 0, 0, 1])


def near(img: np.ndarray, colour: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    return np.abs(img.astype(int) - np.array(colour)).max(axis=-1) <= tol


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("imported")
    frames = demo_frames(3)
    out = {}
    for kind, points in (("points", 300_000), ("obj", 0), ("ply-colour", 0)):
        export(kind, root / f"src-{kind}", frames, points=points)
        import_sequence(root / f"src-{kind}", root / kind, ImportOptions(workers=1))
        out[kind] = root / kind
    # a BuildingVolumes converter folder of the same frames (DXT1 textures, positions already in Unity's frame)
    write_sequence(
        root / "src-bv",
        [Frame(f.mesh.positions_m, uv=f.mesh.uv, faces=f.mesh.faces, texture=f.texture) for f in frames],
    )
    import_sequence(root / "src-bv", root / "bv", ImportOptions(workers=1))
    out["bv"] = root / "bv"
    return out


@pytest.fixture(scope="module")
def demo_video() -> Renderer:
    r = Renderer(assets.default_asset_path(), backend=BACKEND, tag=False)
    yield r
    r.close()


@pytest.mark.parametrize("distance_m", [1.0, 1.5, 3.0])
def test_point_splats_cover_the_figure_without_holes(imported, demo_video: Renderer, distance_m: float) -> None:
    pose = head_at(distance_m)
    silhouette = demo_video.render(pose, VIEW, t_s=0.0).max(axis=-1) > 0
    with Renderer(imported["points"], backend=BACKEND, tag=False) as r:
        img = r.render(pose, VIEW, t_s=0.0)
        drawn = r.last_points
    covered = img.max(axis=-1) > 0
    inside = binary_erosion(silhouette, iterations=2)  # splat edges may fall a pixel or two short of the mesh's
    holes = int((inside & ~covered).sum())
    spill = int((covered & ~binary_dilation(silhouette, iterations=2)).sum())
    print(f"{distance_m} m: {drawn}, {int(inside.sum())} px inside, {holes} holes, {spill} px outside")
    assert inside.sum() > 3000
    assert holes <= 0.001 * inside.sum(), (holes, drawn)
    # splats grow with the point spacing, not without bound: little spills past the silhouette
    assert spill < 0.25 * silhouette.sum(), spill
    # the figure's colours come through the points
    assert near(img, atlas.SHIRT).sum() > 0.1 * near(demo_video.render(pose, VIEW, t_s=0.0), atlas.SHIRT).sum()
    assert near(img, atlas.TROUSERS).sum() > 500


def test_point_levels_follow_distance_and_budget(imported) -> None:
    with Renderer(imported["points"], backend=BACKEND, tag=False) as r:
        r.render(head_at(3.0), VIEW, t_s=0.0)
        far = dict(r.last_points)
        r.render(head_at(1.0), VIEW, t_s=0.0)
        close = dict(r.last_points)
    assert far["points"] < close["points"] <= 60_000
    assert far["spacing_m"] > close["spacing_m"]
    with Renderer(imported["points"], backend=BACKEND, tag=False, max_points=None, point_spacing_px=0.5) as r:
        img = r.render(head_at(1.5), VIEW, t_s=0.0)
        assert r.last_points["points"] == 300_000  # every point, when asked for
    assert (img.max(axis=-1) > 0).sum() > 3000


def test_vertex_coloured_mesh_renders_its_colours(imported, demo_video: Renderer) -> None:
    pose = head_at(2.0)
    expected = demo_video.render(pose, VIEW, t_s=0.0)
    with Renderer(imported["ply-colour"], backend=BACKEND, tag=False) as r:
        img = r.render(pose, VIEW, t_s=0.0)
    fg_a, fg_b = expected.max(axis=-1) > 0, img.max(axis=-1) > 0
    assert (fg_a & fg_b).sum() / (fg_a | fg_b).sum() > 0.97
    for colour in (atlas.SHIRT, atlas.TROUSERS, atlas.SKIN):
        assert near(img, colour).sum() > 0.5 * near(expected, colour).sum(), colour


def test_imported_textured_sequence_renders_like_the_demo(imported, demo_video: Renderer) -> None:
    pose = head_at(2.0)
    with Renderer(imported["obj"], backend=BACKEND) as r:
        for i in range(3):
            a = r.render(pose, VIEW, t_s=i / 30)
            b = demo_video.render(pose, VIEW, t_s=i / 30)
            differ = (np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > 40).mean()
            assert differ < 0.003, (i, differ)


def test_a_buildingvolumes_sequence_renders_like_the_demo(imported, demo_video: Renderer) -> None:
    """Its frames stand where the demo's do, face the same way, and show their textures the right way up (the
    DXT1 compression of the converter's textures aside)."""
    pose = head_at(2.0)
    with Renderer(imported["bv"], backend=BACKEND) as r:
        for i in range(3):
            a = r.render(pose, VIEW, t_s=i / 30)
            b = demo_video.render(pose, VIEW, t_s=i / 30)
            differ = (np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > 40).mean()
            print(f"frame {i}: {differ:.4f} of the pixels differ")
            assert differ < 0.003, (i, differ)
