"""The decoder thread's preparation of a volumetric frame (server/render/decoded_frame.py): the outline, the RGBA
texture, on the real demo's frames. The GL side (an RGBA upload draws the same picture) is in gl_checks.py."""

from __future__ import annotations

import numpy as np
import pytest

import assets
from server.asset import load
from server.render.content_box import with_outline
from server.render.decoded_frame import prepare_for_upload, rgba_texture


def test_rgba_texture_adds_an_opaque_alpha_and_keeps_the_colours() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    rgba = rgba_texture(rgb)
    assert rgba.shape == (5, 7, 4) and rgba.dtype == np.uint8
    assert np.array_equal(rgba[..., :3], rgb) and (rgba[..., 3] == 255).all()
    assert rgba_texture(rgba) is rgba
    for bad in (np.zeros((5, 7), np.uint8), np.zeros((5, 7, 2), np.uint8), np.zeros((5, 7, 3), np.float32)):
        with pytest.raises(ValueError, match="a texture is"):
            rgba_texture(bad)


def test_a_prepared_frame_has_the_outline_and_the_same_picture_as_rgba() -> None:
    video = load(assets.default_asset_path())
    frame = video.reader().frame(9)
    prepared = prepare_for_upload(frame)
    assert np.array_equal(prepared.outline_m, with_outline(frame).outline_m)
    assert prepared.mesh is frame.mesh and prepared.index == frame.index
    assert np.array_equal(prepared.texture[..., :3], frame.texture) and prepared.texture.shape[2] == 4


def test_a_mesh_video_is_prepared_for_upload() -> None:
    """The renderer's playback and the server's cache fill take their preparation from one place; a point cloud's
    (none) is exercised by the point-cloud renders in test_import_render.py."""
    from server.render.decoded_frame import preparation

    assert preparation(load(assets.default_asset_path())) is prepare_for_upload
