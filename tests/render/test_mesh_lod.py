"""Mesh levels of detail (server/render/mesh_lod.py) on the demo's own meshes, no GL: each level has about half the
faces of the one before, its measured deviation is what an independent measure of the same distance finds, its
texture coordinates put the texture where it was, and the level chosen follows the screen-space rule."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import assets
from server.asset import load
from server.asset.types import MeshFrame
from server.render.mesh_lod import MeshLevels, build_levels, single_level
from server.render.playback import Prefetcher


@pytest.fixture(scope="module")
def demo_frame() -> Any:
    video = load(assets.default_asset_path())
    prefetch = Prefetcher(video, wait=True)
    try:
        return prefetch.get(7)
    finally:
        prefetch.close()


@pytest.fixture(scope="module")
def levels(demo_frame: Any) -> MeshLevels:
    return build_levels(demo_frame.mesh)


def _level(levels: MeshLevels, k: int) -> tuple[np.ndarray, np.ndarray]:
    first, count = levels.faces[k]
    return levels.mesh.positions_m, np.asarray(levels.mesh.faces[first : first + count], np.int64)


def test_each_level_halves_the_faces_and_level_0_is_the_mesh(levels: MeshLevels, demo_frame: Any) -> None:
    mesh = demo_frame.mesh
    assert levels.count >= 3
    assert levels.faces[0] == (0, len(mesh.faces)) and levels.error_m[0] == 0.0
    np.testing.assert_array_equal(levels.mesh.faces[: len(mesh.faces)], mesh.faces)
    np.testing.assert_array_equal(levels.mesh.positions_m[: len(mesh.positions_m)], mesh.positions_m)
    np.testing.assert_array_equal(levels.mesh.uv[: len(mesh.uv)], mesh.uv)
    for k in range(1, levels.count):
        before, now = levels.faces[k - 1][1], levels.faces[k][1]
        assert 0.4 * before <= now <= 0.6 * before, (k, before, now)
        assert levels.faces[k][0] == levels.faces[k - 1][0] + before  # one after the other
        assert levels.error_m[k] > levels.error_m[k - 1]
    # every level's faces index its own vertices: after the ones before it
    for k in range(1, levels.count):
        _, faces = _level(levels, k)
        _, faces_before = _level(levels, k - 1)
        assert faces.min() > faces_before.max()
    assert levels.mesh.faces.max() == len(levels.mesh.positions_m) - 1


def test_the_deviation_is_the_distance_between_the_surfaces(levels: MeshLevels, demo_frame: Any) -> None:
    """An independent measure: the distance from each vertex of one surface to points sampled densely on the other
    (scipy's KD tree, no libigl), which can only be larger than the distance to the surface, by at most the
    samples' spacing."""
    mesh = demo_frame.mesh
    original = trimesh.Trimesh(mesh.positions_m, mesh.faces, process=False)
    original_samples, _ = trimesh.sample.sample_surface_even(original, 400_000, seed=1)
    for k in range(1, levels.count):
        positions, faces = _level(levels, k)
        level = trimesh.Trimesh(positions, faces, process=False)
        used = np.unique(faces)
        level_samples, _ = trimesh.sample.sample_surface_even(level, 400_000, seed=1)
        spacing_m = 2.0 * np.sqrt(level.area / len(level_samples))
        to_level = cKDTree(level_samples).query(mesh.positions_m)[0].max()
        to_original = cKDTree(original_samples).query(positions[used])[0].max()
        sampled = max(to_level, to_original)
        assert levels.error_m[k] <= sampled + 1e-6, (k, levels.error_m[k], sampled)
        assert sampled - spacing_m <= levels.error_m[k], (k, levels.error_m[k], sampled, spacing_m)


def test_texture_coordinates_stay_on_their_side_of_every_seam(levels: MeshLevels, demo_frame: Any) -> None:
    """No level's triangle takes one corner's coordinate from the other side of a seam (where the mesh has two
    vertices in one place), which would smear the atlas across it. The colours a level shows are checked where
    they are seen, in the rendered picture (gl_lod.py)."""
    mesh = demo_frame.mesh

    def span(values: np.ndarray, faces: np.ndarray) -> np.ndarray:
        corners = values[faces]  # (F, 3, C)
        return np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)

    def stretch(uv: np.ndarray, positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Atlas units per metre across each face: a face with a corner across a seam spans the atlas."""
        return span(uv, faces) / np.maximum(span(positions, faces), 1e-9)

    most = stretch(mesh.uv, mesh.positions_m, mesh.faces).max()
    for k in range(1, levels.count):
        positions, faces = _level(levels, k)
        # a coarser face may stretch its texture more than the original's (its corners moved), a few of them up to
        # several times; one across a seam would stretch it tens of times
        stretched = stretch(levels.mesh.uv, positions, faces)
        assert (stretched > 2.0 * most).mean() < 0.01 and stretched.max() < 20.0 * most, (k, float(stretched.max()))


def test_the_coarsest_level_within_the_pixels_is_chosen(levels: MeshLevels) -> None:
    e = levels.error_m
    assert levels.choose(px_per_m=1.0 / e[1] * 0.99, max_error_px=1.0) == 1
    assert levels.choose(px_per_m=1.0 / e[1] * 1.01, max_error_px=1.0) == 0
    assert levels.choose(px_per_m=1.0 / e[-1] * 0.99, max_error_px=1.0) == levels.count - 1
    assert levels.choose(px_per_m=1e9, max_error_px=1.0) == 0
    assert levels.choose(px_per_m=1.0, max_error_px=0.0) == 0  # 0 px: full detail only


def test_vertex_colours_are_interpolated_too() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    positions = np.asarray(sphere.vertices, np.float32)
    colours = np.clip((positions / 0.3 + 1.0) * 127.5, 0, 255).astype(np.uint8)  # a smooth function of position
    mesh = MeshFrame(positions_m=positions, uv=None, faces=np.asarray(sphere.faces, np.uint32), colours=colours)
    levels = build_levels(mesh)
    assert levels.count >= 3 and levels.mesh.uv is None
    for k in range(1, levels.count):
        positions_k, faces = _level(levels, k)
        used = np.unique(faces)
        expected = np.clip((positions_k[used] / 0.3 + 1.0) * 127.5, 0, 255)
        assert np.abs(levels.mesh.colours[used].astype(float) - expected).max() < 8.0, k


def test_a_mesh_too_small_to_decimate_is_its_own_level() -> None:
    box = trimesh.creation.box()
    mesh = MeshFrame(
        np.asarray(box.vertices, np.float32), np.zeros((len(box.vertices), 2), np.float32), box.faces.astype(np.uint32)
    )
    levels = build_levels(mesh)
    assert levels.count == 1 and levels.mesh is mesh
    assert single_level(mesh).choose(px_per_m=1.0) == 0
