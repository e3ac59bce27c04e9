"""The foveation pass: the full-resolution eyes packed on the GPU into the smaller frame that goes to the encoder
(layout and numpy reference: server/protocol/foveation.py; docs/foveation.md).

Nine framebuffer blits per eye, one per region of the layout's 3 x 3 grid: the centre copied pixel for pixel
(GL_NEAREST), the edges and corners scaled down with GL_LINEAR. With the default edge ratio 2 each packed pixel is
sampled at the shared corner of the 2 x 2 texels it stands for, so the blit is that box's average: the numpy
reference ``foveation.pack`` up to rounding (tests/render/gl_foveation.py). With ratio 3 or 4 it is the bilinear
sample at the box's centre (the periphery is then slightly aliased, not box-filtered).

Measured on llvmpipe (2 cores), 2880x936 stereo: blits ~18 ms per frame, against ~30 ms for a fragment-shader pass
that averages each box with texelFetch, and ~32 ms for rendering the nine regions directly with sub-frustum
projections (the demo's 23k triangles drawn 18 times); on a GPU all three are under a millisecond.
"""

from __future__ import annotations

from OpenGL import GL

from server.protocol.foveation import AxisLayout, FoveationLayout
from server.render.framebuffer import Framebuffer


def _segments(axis: AxisLayout) -> list[tuple[int, int, int, int]]:
    """(eye start, eye end, packed start, packed end) of the axis's three parts, pixels."""
    e, c, pe = axis.edge_px, axis.centre_px, axis.packed_edge_px
    parts = [(0, e, 0, pe), (e, e + c, pe, pe + c), (e + c, axis.eye_px, pe + c, axis.packed_px)]
    return [s for s in parts if s[1] > s[0]]


class FoveationPass:
    """Packs a full-resolution Framebuffer into its own packed one. Use on the thread that owns the context."""

    def __init__(self) -> None:
        self._target: Framebuffer | None = None

    def run(self, source: Framebuffer, layout: FoveationLayout) -> Framebuffer:
        """Pack ``source`` (``layout.views`` eyes side by side at full size) -> the packed framebuffer (owned by
        this pass, reused while the packed size stays the same)."""
        ew, eh = layout.eye_size
        if (source.width, source.height) != (ew * layout.views, eh):
            raise ValueError(f"foveation pass: a {source.width}x{source.height} source does not match {layout}")
        w, h = layout.packed_size
        target = self._target
        if target is None or (target.width, target.height) != (w, h):
            if target is not None:
                target.delete()
            target = self._target = Framebuffer(w, h, depth=False)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, source.fbo)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, target.fbo)
        pw = layout.x.packed_px
        for k in range(layout.views):
            for sx0, sx1, dx0, dx1 in _segments(layout.x):
                for sy0, sy1, dy0, dy1 in _segments(layout.y):
                    whole = (sx1 - sx0, sy1 - sy0) == (dx1 - dx0, dy1 - dy0)
                    GL.glBlitFramebuffer(
                        k * ew + sx0,
                        sy0,
                        k * ew + sx1,
                        sy1,
                        k * pw + dx0,
                        dy0,
                        k * pw + dx1,
                        dy1,
                        GL.GL_COLOR_BUFFER_BIT,
                        GL.GL_NEAREST if whole else GL.GL_LINEAR,
                    )
        return target

    def delete(self) -> None:
        if self._target is not None:
            self._target.delete()
            self._target = None
