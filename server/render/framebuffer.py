"""A single-sampled off-screen framebuffer (RGBA8 colour + 24-bit depth, or colour only) and its RGB read-back.

No multisampling: pyrender's 4x MSAA resolve is most of its cost on llvmpipe (recipes). The renderer draws
with a y-flipped projection, so the rows glReadPixels returns are already top-first: no flip, no extra copy.
"""

from __future__ import annotations

import numpy as np
from OpenGL import GL


class Framebuffer:
    def __init__(self, width: int, height: int, depth: bool = True) -> None:
        self.width, self.height = width, height
        self.fbo = GL.glGenFramebuffers(1)
        self.colour, self.depth = GL.glGenRenderbuffers(2) if depth else (GL.glGenRenderbuffers(1), 0)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self.colour)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, width, height)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self.fbo)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, self.colour)
        if depth:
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

    def delete(self) -> None:
        GL.glDeleteFramebuffers(1, [self.fbo])
        GL.glDeleteRenderbuffers(2 if self.depth else 1, [self.colour, self.depth] if self.depth else [self.colour])
