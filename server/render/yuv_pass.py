"""The colour conversion pass: the rendered RGB frame turned into the encoder's planar YUV 4:2:0 on the GPU, and
read back plane by plane into the video frame's own buffers.

Without it the render thread read back RGB (3 bytes a pixel) and swscale converted it on the CPU (1.5 ms at
776x414 alone, 2-3 ms beside the encoder on the 2-core box). Here one draw fills an R8 target of ``W x 3H/2``:
rows ``0..H-1`` hold Y, rows ``H..3H/2-1`` hold U in columns ``0..W/2-1`` and V in ``W/2..W-1``, so each plane
is one rectangle that ``glReadPixels`` writes straight into a PyAV ``yuv420p`` frame's plane (its row stride
given as ``GL_PACK_ROW_LENGTH``): 1.5 bytes a pixel read back, no copy after.

Used on a hardware GPU only (``use_gpu_conversion``): on Mesa's software rasterisers the pass is slower than
swscale (776x414, 2-core box: pass 2.2 ms on llvmpipe's two threads, swscale 1.5 ms on one; texture fetches
are what llvmpipe is slow at: the same pass writing a constant takes 0.4 ms), so there the renderer reads RGB
and the render worker converts with swscale as before.

The conversion is BT.601 with video ("limited", "tv") range, the matrix and range swscale uses for ``rgb24`` ->
``yuv420p`` by default (what aiortc's encoders were fed before):

    Y  =  16 + ( 65.481 R + 128.553 G +  24.966 B)
    Cb = 128 + (-37.797 R -  74.203 G + 112.000 B)
    Cr = 128 + (112.000 R -  93.786 G -  18.214 B)        (R, G, B in 0..1)

Chroma is the average of each 2x2 block (swscale filters slightly differently: within 2 levels on rendered
frames, tests/render/gl_yuv.py). The numpy reference ``server.render.yuv420.rgb_to_yuv420`` is the test oracle.
"""

from __future__ import annotations

import ctypes

import numpy as np
from OpenGL import GL

from server.render.framebuffer import Framebuffer
from server.render.glprogram import Program
from server.render.yuv420 import BT601_LIMITED, OFFSETS, fits

_VERTEX = """
#version 330 core
void main() {
    // one triangle that covers the viewport
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

_FRAGMENT_TEMPLATE = """
#version 330 core
uniform sampler2D source;   // the RGB frame; texel row 0 = the picture's top row
uniform int height;         // H: rows of Y
uniform int half_width;     // W / 2
out float code;
const vec3 Y = vec3(@Y@) / 255.0;
const vec3 CB = vec3(@CB@) / 255.0;
const vec3 CR = vec3(@CR@) / 255.0;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);  // p.y = row of the output, as read back
    if (p.y < height) {
        code = @Y0@ / 255.0 + dot(Y, texelFetch(source, p, 0).rgb);
        return;
    }
    bool cr = p.x >= half_width;
    ivec2 c = ivec2(cr ? p.x - half_width : p.x, p.y - height) * 2;
    vec3 rgb = 0.25 * (texelFetch(source, c, 0).rgb + texelFetch(source, c + ivec2(1, 0), 0).rgb
                       + texelFetch(source, c + ivec2(0, 1), 0).rgb + texelFetch(source, c + ivec2(1, 1), 0).rgb);
    code = @C0@ / 255.0 + dot(cr ? CR : CB, rgb);
}
"""


def _vec(row: object) -> str:
    return ", ".join(f"{v:.3f}" for v in row)  # type: ignore[attr-defined]


# the matrix written once (server/render/yuv420.py), into the shader's constants
_FRAGMENT = (
    _FRAGMENT_TEMPLATE.replace("@Y@", _vec(BT601_LIMITED[0]))
    .replace("@CB@", _vec(BT601_LIMITED[1]))
    .replace("@CR@", _vec(BT601_LIMITED[2]))
    .replace("@Y0@", f"{OFFSETS[0]:.1f}")
    .replace("@C0@", f"{OFFSETS[1]:.1f}")
)


class Yuv420Pass:
    """Converts a Framebuffer's colour into its own R8 planes target. Use on the thread that owns the context."""

    def __init__(self) -> None:
        self._program = Program(_VERTEX, _FRAGMENT)
        self._source = self._program.uniform("source")
        self._height = self._program.uniform("height")
        self._half_width = self._program.uniform("half_width")
        self._vao = GL.glGenVertexArrays(1)
        self._target: Framebuffer | None = None

    def run(self, source: Framebuffer) -> None:
        """Convert ``source`` (its colour texture, W x H, both even) into the planes target."""
        w, h = source.width, source.height
        if not fits(w, h):
            raise ValueError(f"yuv pass: a {w}x{h} frame is not even in both sizes")
        target = self._target
        if target is None or (target.width, target.height) != (w, h * 3 // 2):
            if target is not None:
                target.delete()
            target = self._target = Framebuffer(w, h * 3 // 2, depth=False, internal_format=GL.GL_R8)
        target.bind()
        GL.glViewport(0, 0, target.width, target.height)
        GL.glDisable(GL.GL_DEPTH_TEST)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glUseProgram(self._program.id)
        GL.glActiveTexture(GL.GL_TEXTURE0)
        GL.glBindTexture(GL.GL_TEXTURE_2D, source.colour)
        GL.glUniform1i(self._source, 0)
        GL.glUniform1i(self._height, h)
        GL.glUniform1i(self._half_width, w // 2)
        GL.glBindVertexArray(self._vao)
        GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3)
        GL.glBindVertexArray(0)

    def read(self, planes: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Read the last frame converted into ``planes``: Y (H, stride >= W), U and V (H/2, stride >= W/2), uint8,
        C-contiguous rows (a PyAV frame's planes: rows may be padded)."""
        target = self._target
        assert target is not None, "Yuv420Pass.read before run"
        w, h = target.width, target.height * 2 // 3
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, target.fbo)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        rects = ((0, 0, w, h), (0, h, w // 2, h // 2), (w // 2, h, w // 2, h // 2))
        try:
            for plane, (x, y, pw, ph) in zip(planes, rects, strict=True):
                if plane.dtype != np.uint8 or plane.ndim != 2 or plane.shape[0] < ph or plane.shape[1] < pw:
                    raise ValueError(f"yuv pass: a plane of {plane.shape} {plane.dtype} cannot hold {pw}x{ph}")
                if not plane.flags.c_contiguous or not plane.flags.writeable:
                    raise ValueError("yuv pass: planes must be writeable C-contiguous arrays")
                GL.glPixelStorei(GL.GL_PACK_ROW_LENGTH, plane.shape[1])
                GL.glReadPixels(x, y, pw, ph, GL.GL_RED, GL.GL_UNSIGNED_BYTE, ctypes.c_void_p(plane.ctypes.data))
        finally:
            GL.glPixelStorei(GL.GL_PACK_ROW_LENGTH, 0)

    def delete(self) -> None:
        if self._target is not None:
            self._target.delete()
            self._target = None
        GL.glDeleteVertexArrays(1, [self._vao])
        self._program.delete()
