"""The unlit textured shader (volumetric captures have their lighting baked into the texture)."""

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


def _compile(kind: int, source: str) -> int:
    shader = GL.glCreateShader(kind)
    GL.glShaderSource(shader, source)
    GL.glCompileShader(shader)
    if not GL.glGetShaderiv(shader, GL.GL_COMPILE_STATUS):
        log = GL.glGetShaderInfoLog(shader).decode(errors="replace")
        raise RuntimeError(f"shader compile failed: {log}")
    return shader


class UnlitProgram:
    """Compiled program with its ``mvp`` uniform location. Create on the thread that owns the context."""

    def __init__(self) -> None:
        vs = _compile(GL.GL_VERTEX_SHADER, VERTEX_SHADER)
        fs = _compile(GL.GL_FRAGMENT_SHADER, FRAGMENT_SHADER)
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
        GL.glUniform1i(GL.glGetUniformLocation(self.id, "base_colour"), 0)

    def delete(self) -> None:
        GL.glDeleteProgram(self.id)
