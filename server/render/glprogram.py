"""The shaders: unlit textured and unlit vertex-coloured meshes (volumetric captures have their lighting baked
in), and screen-space point splats for point clouds."""

from __future__ import annotations

from OpenGL import GL

VERTEX_SHADER = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec2 uv;
uniform mat4 mvp;
out vec2 v_uv;
void main() {
    // texture images are uploaded with row 0 at the top, so sample at 1 - v (v = 0 is the bottom row)
    v_uv = vec2(uv.x, 1.0 - uv.y);
    gl_Position = mvp * vec4(position, 1.0);
}
"""

FRAGMENT_SHADER = """
#version 330 core
in vec2 v_uv;
uniform sampler2D base_colour;
out vec4 colour;
void main() {
    colour = vec4(texture(base_colour, v_uv).rgb, 1.0);
}
"""

COLOUR_VERTEX_SHADER = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 2) in vec3 vertex_colour;  // uint8 RGB, normalised
uniform mat4 mvp;
out vec3 v_colour;
void main() {
    v_colour = vertex_colour;
    gl_Position = mvp * vec4(position, 1.0);
}
"""

COLOUR_FRAGMENT_SHADER = """
#version 330 core
in vec3 v_colour;
out vec4 colour;
void main() {
    colour = vec4(v_colour, 1.0);
}
"""

# A point's splat is a screen-aligned square whose side follows its distance: splat_px_m is the side in pixels
# at 1 m (the cloud's point spacing x the splat scale x the focal length in pixels), gl_Position.w the point's
# depth in front of the eye. Squares, not discs: on llvmpipe a discarding fragment shader costs more than the
# few pixels a disc would save, and the splats overlap anyway.
POINT_VERTEX_SHADER = """
#version 330 core
layout(location = 0) in vec3 position;
layout(location = 2) in vec3 point_colour;  // uint8 RGB, normalised
uniform mat4 mvp;
uniform float splat_px_m;
uniform float max_splat_px;
out vec3 v_colour;
void main() {
    gl_Position = mvp * vec4(position, 1.0);
    gl_PointSize = clamp(splat_px_m / max(gl_Position.w, 1e-3), 1.0, max_splat_px);
    v_colour = point_colour;
}
"""


def _compile(kind: int, source: str) -> int:
    shader = GL.glCreateShader(kind)
    GL.glShaderSource(shader, source)
    GL.glCompileShader(shader)
    if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
        log = GL.glGetShaderInfoLog(shader).decode(errors="replace")
        raise RuntimeError(f"shader compile failed: {log}")
    return shader


class Program:
    """A compiled program with its ``mvp`` uniform location. Create on the thread that owns the context."""

    def __init__(self, vertex_source: str, fragment_source: str) -> None:
        vs = _compile(GL.GL_VERTEX_SHADER, vertex_source)
        fs = _compile(GL.GL_FRAGMENT_SHADER, fragment_source)
        self.id = GL.glCreateProgram()
        GL.glAttachShader(self.id, vs)
        GL.glAttachShader(self.id, fs)
        GL.glLinkProgram(self.id)
        if not GL.glGetProgramiv(self.id, GL.GL_LINK_STATUS):
            raise RuntimeError(f"program link failed: {GL.glGetProgramInfoLog(self.id).decode(errors='replace')}")
        GL.glDeleteShader(vs)
        GL.glDeleteShader(fs)
        self.mvp = GL.glGetUniformLocation(self.id, "mvp")
        GL.glUseProgram(self.id)

    def uniform(self, name: str) -> int:
        return GL.glGetUniformLocation(self.id, name)

    def delete(self) -> None:
        GL.glDeleteProgram(self.id)


class UnlitProgram(Program):
    """The textured mesh program (texture unit 0)."""

    def __init__(self) -> None:
        super().__init__(VERTEX_SHADER, FRAGMENT_SHADER)
        GL.glUniform1i(self.uniform("base_colour"), 0)


class VertexColourProgram(Program):
    def __init__(self) -> None:
        super().__init__(COLOUR_VERTEX_SHADER, COLOUR_FRAGMENT_SHADER)


class PointSplatProgram(Program):
    """Point splats (draw GL_POINTS with GL_PROGRAM_POINT_SIZE enabled): set ``splat_px_m`` per draw."""

    def __init__(self) -> None:
        super().__init__(POINT_VERTEX_SHADER, COLOUR_FRAGMENT_SHADER)
        self.splat_px_m = self.uniform("splat_px_m")
        self.max_splat_px = self.uniform("max_splat_px")
