"""A textured mesh resident on the GPU, updated IN PLACE (glBufferSubData / glTexSubImage2D) when the sizes
match, which is what makes volumetric playback cheap (re-creating buffers and textures costs far more)."""

from __future__ import annotations

import ctypes

import numpy as np
from OpenGL import GL

from server.asset.types import MeshFrame


class GpuMesh:
    """VAO + position/uv/index buffers + one RGB texture. Use on the thread that owns the GL context."""

    def __init__(self) -> None:
        self.vao = GL.glGenVertexArrays(1)
        self.vbo_pos, self.vbo_uv, self.ebo = GL.glGenBuffers(3)
        self.texture = GL.glGenTextures(1)
        self._sizes: dict[str, int] = {}
        self._tex_size: tuple[int, int] | None = None
        self.n_indices = 0
        GL.glBindVertexArray(self.vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.vbo_pos)
        GL.glEnableVertexAttribArray(0)
        GL.glVertexAttribPointer(0, 3, GL.GL_FLOAT, GL.GL_FALSE, 0, ctypes.c_void_p(0))
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.vbo_uv)
        GL.glEnableVertexAttribArray(1)
        GL.glVertexAttribPointer(1, 2, GL.GL_FLOAT, GL.GL_FALSE, 0, ctypes.c_void_p(0))
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self.ebo)
        GL.glBindVertexArray(0)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
        for pname, value in (
            (GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR),
            (GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR),
            (GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_EDGE),
            (GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE),
        ):
            GL.glTexParameteri(GL.GL_TEXTURE_2D, pname, value)

    def _buffer(self, target: int, name: str, buf: int, data: np.ndarray) -> None:
        GL.glBindBuffer(target, buf)
        if self._sizes.get(name) == data.nbytes:
            GL.glBufferSubData(target, 0, data.nbytes, data)
        else:
            GL.glBufferData(target, data.nbytes, data, GL.GL_DYNAMIC_DRAW)
            self._sizes[name] = data.nbytes

    def set_mesh(self, mesh: MeshFrame) -> None:
        GL.glBindVertexArray(self.vao)
        self._buffer(GL.GL_ARRAY_BUFFER, "pos", self.vbo_pos, np.ascontiguousarray(mesh.positions_m, np.float32))
        self._buffer(GL.GL_ARRAY_BUFFER, "uv", self.vbo_uv, np.ascontiguousarray(mesh.uv, np.float32))
        self._buffer(GL.GL_ELEMENT_ARRAY_BUFFER, "idx", self.ebo, np.ascontiguousarray(mesh.faces, np.uint32))
        GL.glBindVertexArray(0)
        self.n_indices = int(mesh.faces.size)

    def set_texture(self, image: np.ndarray) -> None:
        """``image``: (H, W, 3) uint8 RGB, row 0 at the top (the shader flips v)."""
        h, w = image.shape[:2]
        data = np.ascontiguousarray(image, dtype=np.uint8)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
        GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
        if self._tex_size == (w, h):
            GL.glTexSubImage2D(GL.GL_TEXTURE_2D, 0, 0, 0, w, h, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, data)
        else:
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGB8, w, h, 0, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, data)
            self._tex_size = (w, h)

    def draw(self) -> None:
        GL.glActiveTexture(GL.GL_TEXTURE0)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
        GL.glBindVertexArray(self.vao)
        GL.glDrawElements(GL.GL_TRIANGLES, self.n_indices, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        GL.glBindVertexArray(0)

    def delete(self) -> None:
        GL.glDeleteBuffers(3, [self.vbo_pos, self.vbo_uv, self.ebo])
        GL.glDeleteVertexArrays(1, [self.vao])
        GL.glDeleteTextures([self.texture])
