"""A single-sampled off-screen framebuffer (RGBA8 colour + 24-bit depth, or colour only) and its RGB read-back.

The colour is a texture, so that a later pass can sample it (server/render/yuv_pass.py); depth is a renderbuffer.
No multisampling: pyrender's 4x MSAA resolve is most of its cost on llvmpipe (recipes). The renderer draws
with a y-flipped projection, so the rows glReadPixels returns are already top-first: no flip, no extra copy.
"""

from __future__ import annotations

import ctypes

import numpy as np
from OpenGL import GL


class Framebuffer:
    def __init__(self, width: int, height: int, depth: bool = True, internal_format: int = GL.GL_RGBA8) -> None:
        self.width, self.height = width, height
        self.fbo = GL.glGenFramebuffers(1)
        self.colour = GL.glGenTextures(1)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self.colour)
        GL.glTexStorage2D(GL.GL_TEXTURE_2D, 1, internal_format, width, height)
        for pname in (GL.GL_TEXTURE_MIN_FILTER, GL.GL_TEXTURE_MAG_FILTER):
            GL.glTexParameteri(GL.GL_TEXTURE_2D, pname, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self.fbo)
        GL.glFramebufferTexture2D(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_TEXTURE_2D, self.colour, 0)
        self.depth = 0
        if depth:
            self.depth = GL.glGenRenderbuffers(1)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self.depth)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, width, height)
            GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, self.depth)
        status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"off-screen framebuffer {width}x{height} incomplete (status 0x{int(status):x})")

    def bind(self) -> None:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self.fbo)

    def read_rgb(self) -> np.ndarray:
        """A new (height, width, 3) uint8 array with the framebuffer's pixels, row 0 as drawn first."""
        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self.fbo)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glReadPixels(0, 0, self.width, self.height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, out)
        return out

    def read_rgba_into(self, rows: np.ndarray) -> None:
        """Read the framebuffer's pixels as RGBA into ``rows``: (height, >= 4 * width) uint8, C-contiguous, the row
        stride a multiple of 4 (a PyAV ``rgba`` frame's plane, rows padded to its line size). RGBA is the
        framebuffer's own layout: no per-pixel repacking (RGB is 0.5 ms at 640x480 on llvmpipe, RGBA 0.07), and
        the read goes straight into the video frame, without the GIL (PyOpenGL's ctypes call)."""
        if rows.dtype != np.uint8 or rows.ndim != 2 or rows.shape[0] < self.height or rows.shape[1] < 4 * self.width:
            raise ValueError(
                f"read_rgba_into: rows of {rows.shape} {rows.dtype} cannot hold {self.width}x{self.height}"
            )
        if rows.shape[1] % 4 or not rows.flags.c_contiguous or not rows.flags.writeable:
            raise ValueError("read_rgba_into: rows must be writeable, C-contiguous, with a stride a multiple of 4")
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self.fbo)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 4)
        GL.glPixelStorei(GL.GL_PACK_ROW_LENGTH, rows.shape[1] // 4)
        try:
            GL.glReadPixels(
                0, 0, self.width, self.height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, ctypes.c_void_p(rows.ctypes.data)
            )
        finally:
            GL.glPixelStorei(GL.GL_PACK_ROW_LENGTH, 0)

    def read_depth(self, x: int, y: int, width: int, height: int) -> np.ndarray:
        """A new (height, width) float32 array of the window depths [0, 1] of the rectangle at (x, y), rows in the
        order drawn (top-first, as read_rgb)."""
        return self._read_depth(x, y, width, height, np.float32, GL.GL_FLOAT)

    def read_depth_u32(self, x: int, y: int, width: int, height: int) -> np.ndarray:
        """:meth:`read_depth` as 32-bit normalised integers ((height, width) uint32, 0xFFFFFFFF = depth 1): GL's own
        conversion of the 24-bit buffer, cheaper than to floats."""
        return self._read_depth(x, y, width, height, np.uint32, GL.GL_UNSIGNED_INT)

    def _read_depth(self, x: int, y: int, width: int, height: int, dtype: type, gl_type: int) -> np.ndarray:
        """The rectangle's depth as a new (height, width) array of ``dtype``, read as ``gl_type`` (4 bytes each)."""
        out = np.empty((height, width), dtype=dtype)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self.fbo)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 4)
        GL.glReadPixels(x, y, width, height, GL.GL_DEPTH_COMPONENT, gl_type, out)
        return out

    def delete(self) -> None:
        GL.glDeleteFramebuffers(1, [self.fbo])
        GL.glDeleteTextures([self.colour])
        if self.depth:
            GL.glDeleteRenderbuffers(1, [self.depth])
