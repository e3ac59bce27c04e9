"""What a volumetric playback's decoder thread does to each frame it decodes, before a renderer uploads it (and
before the server's decoded-frame cache keeps it): the mesh's outline for the content viewport
(server/render/content_box.py ``with_outline``) and the texture as RGBA.

RGBA because that is what the GL keeps: on Mesa's llvmpipe an RGB upload (``glTexSubImage2D`` with ``GL_RGB``) is
converted texel by texel on the render thread, several times slower than an RGBA one (docs/measurements.md,
2026-12-24, "the render thread trimmed"), at every content frame the renderer shows. The decoder's thread adds the
alpha channel once per frame kept; the kept textures grow by a third.

No GL here: the decoder thread never touches it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from server.render.content_box import with_outline


def rgba_texture(image: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8 RGBA (alpha 255) of an (H, W, 3) RGB or (H, W, 4) RGBA uint8 image (returned as it is)."""
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ValueError(f"a texture is (H, W, 3 or 4) uint8, got {image.shape} {image.dtype}")
    if image.shape[2] == 4:
        return image
    out = np.empty((*image.shape[:2], 4), dtype=np.uint8)
    out[..., :3] = image
    out[..., 3] = 255
    return out


def prepare_for_upload(frame: Any) -> Any:
    """A decoded ``VolumetricFrame`` (server/asset/volumetric.py) with its outline filled in and its texture RGBA."""
    frame = with_outline(frame)
    if frame.texture is None:
        return frame
    return dataclasses.replace(frame, texture=rgba_texture(frame.texture))


def read_prepared(reader: Any, index: int, prepare: Callable[[Any], Any] | None, levels: int | None = None) -> Any:
    """Frame ``index`` from a video's reader (with ``levels`` of a point cloud's detail when given), put through
    ``prepare`` (:func:`preparation`'s; None: as read): what the playback's decoder thread and the server's cache
    fill each make of a frame before the decoded-frame cache is offered it."""
    frame = reader.frame(index) if levels is None else reader.frame(index, levels)
    return frame if prepare is None else prepare(frame)


def preparation(video: Any) -> Callable[[Any], Any] | None:
    """What a playback of ``video`` does to each frame it decodes (and the server's cache fill, so that the frames
    kept are the ones a renderer would make): :func:`prepare_for_upload` for a mesh video, nothing for a point
    cloud (its frames are points, with no outline or texture to prepare)."""
    from server.asset import PointCloudVideo

    return None if isinstance(video, PointCloudVideo) else prepare_for_upload
