"""Meshes and point clouds resident on the GPU, updated IN PLACE (glBufferSubData / glTexSubImage2D) when the
sizes match, which is what makes volumetric playback cheap (re-creating buffers and textures costs far more)."""

from __future__ import annotations

import ctypes

import numpy as np
from OpenGL import GL

from server.asset.types import MeshFrame, PointFrame


class _Buffers:
    def __init__(self) -> None:
        self.vao = GL.glGenVertexArrays(1)
        self._sizes: dict[int, int] = {}

    def upload(self, target: int, buf: int, data: np.ndarray) -> None:
        """Into ``buf``: in place when it already has this size, else reallocated (with the VAO bound)."""
        GL.glBindBuffer(target, buf)
        if self._sizes.get(buf) == data.nbytes:
            GL.glBufferSubData(target, 0, data.nbytes, data)
        else:
            GL.glBufferData(target, data.nbytes, data, GL.GL_DYNAMIC_DRAW)
            self._sizes[buf] = data.nbytes


def _attribute(location: int, buf: int, size: int, kind: int, normalised: bool) -> None:
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buf)
    GL.glEnableVertexAttribArray(location)
    GL.glVertexAttribPointer(location, size, kind, GL.GL_TRUE if normalised else GL.GL_FALSE, 0, ctypes.c_void_p(0))


class GpuMesh(_Buffers):
    """VAO + position/uv/colour/index buffers + one RGB texture. Use on the thread that owns the GL context.
    Attribute locations: 0 position, 1 uv, 2 vertex colour (uint8, normalised)."""

    def __init__(self) -> None:
        super().__init__()
        self.vbo_pos, self.vbo_uv, self.vbo_colour, self.ebo = GL.glGenBuffers(4)
        self.texture = GL.glGenTextures(1)
        self._tex_size: tuple[int, int, bool] | None = None  # width, height, RGBA
        self.n_indices = 0
        GL.glBindVertexArray(self.vao)
        _attribute(0, self.vbo_pos, 3, GL.GL_FLOAT, False)
        _attribute(1, self.vbo_uv, 2, GL.GL_FLOAT, False)
        _attribute(2, self.vbo_colour, 3, GL.GL_UNSIGNED_BYTE, True)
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

    def set_mesh(self, mesh: MeshFrame) -> None:
        GL.glBindVertexArray(self.vao)
        self.upload(GL.GL_ARRAY_BUFFER, self.vbo_pos, np.ascontiguousarray(mesh.positions_m, np.float32))
        if mesh.uv is not None:
            self.upload(GL.GL_ARRAY_BUFFER, self.vbo_uv, np.ascontiguousarray(mesh.uv, np.float32))
        if mesh.colours is not None:
            self.upload(GL.GL_ARRAY_BUFFER, self.vbo_colour, np.ascontiguousarray(mesh.colours, np.uint8))
        self.upload(GL.GL_ELEMENT_ARRAY_BUFFER, self.ebo, np.ascontiguousarray(mesh.faces, np.uint32))
        GL.glBindVertexArray(0)
        self.n_indices = int(mesh.faces.size)

    def set_texture(self, image: np.ndarray) -> None:
        """``image``: (H, W, 3) uint8 RGB or (H, W, 4) RGBA, row 0 at the top (the shader flips v). RGBA uploads
        as it is; RGB is converted by the GL on this thread (on llvmpipe several times slower:
        server/render/decoded_frame.py has the decoder thread add the alpha)."""
        h, w = image.shape[:2]
        rgba = image.ndim == 3 and image.shape[2] == 4
        data = np.ascontiguousarray(image, dtype=np.uint8)
        fmt, internal = (GL.GL_RGBA, GL.GL_RGBA8) if rgba else (GL.GL_RGB, GL.GL_RGB8)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
        GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
        if self._tex_size == (w, h, rgba):
            GL.glTexSubImage2D(GL.GL_TEXTURE_2D, 0, 0, 0, w, h, fmt, GL.GL_UNSIGNED_BYTE, data)
        else:
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, internal, w, h, 0, fmt, GL.GL_UNSIGNED_BYTE, data)
            self._tex_size = (w, h, rgba)

    def draw(self, first_face: int = 0, faces: int | None = None) -> None:
        """Faces ``first_face .. first_face + faces - 1`` (all by default): one level of a MeshLevels' mesh."""
        count = self.n_indices - 3 * first_face if faces is None else 3 * faces
        GL.glActiveTexture(GL.GL_TEXTURE0)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self.texture)
        GL.glBindVertexArray(self.vao)
        GL.glDrawElements(GL.GL_TRIANGLES, count, GL.GL_UNSIGNED_INT, ctypes.c_void_p(12 * first_face))
        GL.glBindVertexArray(0)

    def delete(self) -> None:
        GL.glDeleteBuffers(4, [self.vbo_pos, self.vbo_uv, self.vbo_colour, self.ebo])
        GL.glDeleteVertexArrays(1, [self.vao])
        GL.glDeleteTextures([self.texture])


class GpuPoints(_Buffers):
    """A coloured point cloud: VAO + position and colour buffers (locations 0 and 2), drawn as GL_POINTS."""

    def __init__(self) -> None:
        super().__init__()
        self.vbo_pos, self.vbo_colour = GL.glGenBuffers(2)
        self.count = 0
        GL.glBindVertexArray(self.vao)
        _attribute(0, self.vbo_pos, 3, GL.GL_FLOAT, False)
        _attribute(2, self.vbo_colour, 3, GL.GL_UNSIGNED_BYTE, True)
        GL.glBindVertexArray(0)

    def set_points(self, points: PointFrame) -> None:
        GL.glBindVertexArray(self.vao)
        self.upload(GL.GL_ARRAY_BUFFER, self.vbo_pos, np.ascontiguousarray(points.positions_m, np.float32))
        self.upload(GL.GL_ARRAY_BUFFER, self.vbo_colour, np.ascontiguousarray(points.colours, np.uint8))
        GL.glBindVertexArray(0)
        self.count = len(points.positions_m)

    def draw(self, count: int | None = None) -> None:
        """The first ``count`` points (all by default): the levels of detail are stored coarsest first."""
        GL.glBindVertexArray(self.vao)
        GL.glDrawArrays(GL.GL_POINTS, 0, self.count if count is None else min(count, self.count))
        GL.glBindVertexArray(0)

    def delete(self) -> None:
        GL.glDeleteBuffers(2, [self.vbo_pos, self.vbo_colour])
        GL.glDeleteVertexArrays(1, [self.vao])
