"""The decoded video frame as the web client's video texture (client_web/js/xr_renderer.js's fragment shader):
GL_LINEAR with clamp to edge, texel centres at half pixels, no mipmaps, the picture uploaded flipped (row 0 at
v = 1); an eye's part unpacked through the foveation layout, or a content box's video rect.
headset/score/reconstruct.py draws with it."""

from __future__ import annotations

from typing import Any

import numpy as np

from headset.score.viewport import Placement
from server.protocol import frametag
from server.protocol.foveation import AxisLayout, FoveationLayout


def _packed_from_eye(q: np.ndarray, axis: AxisLayout) -> np.ndarray:
    """xr_renderer.js ``packedFromEye``: an eye coordinate (0..1) -> the packed one (0..1) along one axis."""
    return (axis.packed_from_eye(q * axis.eye_px) / axis.packed_px).astype(q.dtype)


def _taps(coord: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """GL_LINEAR with CLAMP_TO_EDGE along one axis of ``n`` texels at continuous coordinates (texel centres at
    integers): the first tap's index and the second's weight (the second tap is the next texel)."""
    t = np.clip(coord, 0.0, n - 1)
    i0 = np.minimum(t.astype(np.intp), max(n - 2, 0))
    return i0, (t - i0).astype(np.float32)


class VideoTexture:
    """The decoded picture as the client's video texture: sampled with GL_LINEAR in the eye's part, the tag strip
    (plus one block of margin, as xr_renderer.js draws it) black; or, with a ``placement``, in the box's video rect
    (clamped within it in both axes, nothing masked). Results are float32 RGB 0..255."""

    def __init__(
        self, picture: np.ndarray, eye: int, eyes: int, layout: FoveationLayout | None, placement: Placement | None
    ) -> None:
        self.picture = picture
        self.h, self.w = picture.shape[:2]
        self.layout = None if placement is not None else layout
        self.du = 1.0 / eyes
        self.u0 = eye * self.du
        self.v0, self.dv = 0.0, 1.0
        self.clamp_v = placement is not None
        b = frametag.block_side_px(self.h)
        self.tag_u, self.tag_v = (frametag.N_BLOCKS + 1) * b / self.w, 2 * b / self.h
        if placement is not None:
            vx, vy, vw, vh = placement.video
            self.u0, self.du = vx / self.w, vw / self.w
            self.v0, self.dv = 1.0 - (vy + vh) / self.h, vh / self.h  # the texture is uploaded flipped
            self.tag_u = self.tag_v = -1.0  # the server never places a box over the tag: nothing masked
        self._texels: np.ndarray | None = None

    def columns(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Quad coordinates u -> (texel column, within the tag strip's columns) as the fragment shader maps them:
        unpacked through the layout, into the eye's part, clamped within it; texel centres at integers."""
        if self.layout is not None:
            u = _packed_from_eye(u, self.layout.x)
        lo, hi = self.u0 + 0.5 / self.w, self.u0 + self.du - 0.5 / self.w
        tex_u = np.clip(self.u0 + u * self.du, lo, hi)
        return tex_u * self.w - 0.5, tex_u < self.tag_u

    def rows(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Quad coordinates v (up) -> (texel row from the top, within the tag strip's rows): the texture is uploaded
        flipped, row 0 of the picture at v = 1."""
        if self.layout is not None:
            v = _packed_from_eye(v, self.layout.y)
        if self.clamp_v:
            tex_v = np.clip(self.v0 + v * self.dv, self.v0 + 0.5 / self.h, self.v0 + self.dv - 0.5 / self.h)
            return (1.0 - tex_v) * self.h - 0.5, np.zeros(np.shape(v), bool)
        return (1.0 - v) * self.h - 0.5, (v >= 1.0 - self.tag_v) & (v <= 1.0)

    def axis_density(self, box: tuple[int, int, int, int], width_px: int, height_px: int) -> tuple[np.ndarray, ...]:
        """Video texels per eye pixel along each axis, per eye column (width_px,) and row (height_px,), where the
        frame's quad is drawn at ``box`` (x, y, w, h eye px; the whole eye without a viewport) before any
        reprojection (which moves the picture, not its density), 0 outside it. The unpacking is separable, so the
        texels per eye pixel of area at (row, col) is the product of the two."""

        def along(n: int, start: int, size: int, texels: Any) -> np.ndarray:
            px = np.arange(n, dtype=np.float64)
            inside = (px >= start) & (px < start + size)
            coord = texels((px + 0.5 - start) / size)[0]
            return np.where(inside, np.abs(np.gradient(coord)), 0.0)

        x, y, w, h = box
        cols = along(width_px, x, w, self.columns)
        rows = along(height_px, y, h, lambda v: self.rows(1.0 - v))  # v runs up, rows down
        return cols, rows

    def sample(self, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        """At 2-D coordinates (col, row of one shape): (*shape, 4) float32 RGBX, 0..255. The four taps are gathered
        as packed 32-bit texels and filtered as four contiguous channels: numpy does both several times faster than
        with 3-byte pixels."""
        if self._texels is None:
            rgbx = np.zeros((self.h * self.w, 4), np.uint8)
            rgbx[:, :3] = self.picture.reshape(-1, 3)
            self._texels = rgbx.view(np.uint32).ravel()
        texels = self._texels
        r0, fy = _taps(row, self.h)
        c0, fx = _taps(col, self.w)
        i00 = r0 * self.w + c0
        dc, dr = (1 if self.w > 1 else 0), (self.w if self.h > 1 else 0)

        def tap(offset: int) -> np.ndarray:
            return np.take(texels, i00 + offset).view(np.uint8).reshape(*i00.shape, 4).astype(np.float32)

        fx, fy = fx[..., None], fy[..., None]
        top = tap(0)
        right = tap(dc)
        right -= top
        right *= fx
        top += right
        bottom = tap(dr)
        right = tap(dr + dc)
        right -= bottom
        right *= fx
        bottom += right
        bottom -= top
        bottom *= fy
        bottom += top
        return bottom
