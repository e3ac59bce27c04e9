// Draws the server's side-by-side stereo video into the XR WebGL layer: each eye's half as a textured quad,
// optionally reprojected (reprojection.js) from the pose the frame was rendered for to the current pose.
// Blend modes: opaque (VR) shows black as black; additive (HoloLens) shows black as transparent by itself;
// alpha-blend (passthrough AR) keys out the black background into alpha. The tag strip (docs/frametag.md) is
// masked so it never shows in the headset. A foveated frame (docs/foveation.md: each eye's centre at full density,
// its periphery packed at 1/ratio) is unpacked here: each eye pixel samples the packed image where the layout the
// frame's metadata names (frame.foveation) put it. A frame with a content viewport has a box per eye:
// drawn as a quad at its place in the eye, sampling the box's rect of the video, nothing elsewhere. Depth
// reprojection draws a grid mesh (depth_mesh.js) instead of the quad, its vertices already in the display's clip space.

import { blockSidePx, N_BLOCKS } from "./frametag.js";
import { createProgram, createQuad, createTexture } from "./gl_quad.js";

const VERTEX_SRC = `#version 300 es
in vec2 a_ndc;
uniform mat4 u_reproject;   // rendered image NDC -> current eye clip space (identity: no reprojection)
uniform vec4 u_box;          // the quad's place in the rendered eye's NDC: centre x, y, half-size x, y
out vec2 v_eye;              // 0..1 across the rendered eye image (or its box), y up
void main() {
  vec4 c = u_reproject * vec4(u_box.xy + a_ndc * u_box.zw, 1.0, 1.0);
  gl_Position = vec4(c.xy, 0.0, c.w);
  v_eye = a_ndc * 0.5 + 0.5;
}`;

const MESH_VERTEX_SRC = `#version 300 es
in vec4 a_clip;              // the vertex in the display eye's clip space (depth_mesh.js)
in vec2 a_quad;              // 0..1 across the rendered eye's box, y up
out vec2 v_eye;
void main() {
  gl_Position = vec4(a_clip.xy, 0.0, a_clip.w);
  v_eye = a_quad;
}`;

const FRAGMENT_SRC = `#version 300 es
precision highp float;       // pixel-exact sampling of eyes up to a few thousand pixels wide
in vec2 v_eye;
uniform sampler2D u_video;
uniform vec4 u_uv_rect;      // u0, v0, du, dv of this eye's part of the texture
uniform vec4 u_uv_clamp;     // lo u, lo v, hi u, hi v: never sample outside this eye's part (or box)
uniform int u_foveated;      // 1: the frame is packed (u_fov_x, u_fov_y: eye, centre, packed sizes in px)
uniform vec3 u_fov_x;
uniform vec3 u_fov_y;
uniform int u_key_black;    // 1: alpha-blend display, black becomes transparent
uniform vec4 u_tag_rect;    // u0, v0, u1, v1 of the tag strip: drawn black
out vec4 o_color;

// eye coordinate (0..1) -> packed coordinate (0..1) along one axis; the layout is symmetric, so y up or down alike
float packedFromEye(float u, vec3 a) {
  float e = (a.x - a.y) * 0.5;
  float pe = (a.z - a.y) * 0.5;
  float r = e / max(pe, 1e-6);
  float x = u * a.x;
  float X = x < e ? x / r : (x < e + a.y ? pe + (x - e) : pe + a.y + (x - e - a.y) / r);
  return X / a.z;
}

void main() {
  vec2 q = v_eye;
  if (u_foveated == 1) q = vec2(packedFromEye(q.x, u_fov_x), packedFromEye(q.y, u_fov_y));
  vec2 v_uv = u_uv_rect.xy + q * u_uv_rect.zw;
  // never sample across into the other eye's half, nor out of a box's rect
  v_uv = clamp(v_uv, u_uv_clamp.xy, u_uv_clamp.zw);
  vec3 c = texture(u_video, v_uv).rgb;
  if (v_uv.x >= u_tag_rect.x && v_uv.x < u_tag_rect.z && v_uv.y >= u_tag_rect.y && v_uv.y <= u_tag_rect.w) {
    c = vec3(0.0);
  }
  float a = 1.0;
  if (u_key_black == 1) a = smoothstep(0.03, 0.10, max(c.r, max(c.g, c.b)));
  o_color = vec4(c * a, a);   // premultiplied alpha
}`;

export class XRVideoRenderer {
  /** @param {WebGL2RenderingContext} gl */
  constructor(gl) {
    this.gl = gl;
    this.quadProgram = this._program(createProgram(gl, VERTEX_SRC, FRAGMENT_SRC, "video"));
    this.meshProgram = this._program(createProgram(gl, MESH_VERTEX_SRC, FRAGMENT_SRC, "video mesh"));
    this.program = this.quadProgram.program;
    this.loc = this.quadProgram.loc;
    this.vao = createQuad(gl, this.loc.ndc);
    this._meshVao = null;
    this.texture = createTexture(gl);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, 1, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array([0, 0, 0, 255]));
    this.hasFrame = false;
    this.videoW = 0;
    this.videoH = 0;
  }

  _program(p) {
    const gl = this.gl;
    const names = { reproject: "u_reproject", box: "u_box", uvRect: "u_uv_rect", uvClamp: "u_uv_clamp",
      foveated: "u_foveated", fovX: "u_fov_x", fovY: "u_fov_y", video: "u_video", key: "u_key_black", tag: "u_tag_rect" };
    const loc = { ndc: gl.getAttribLocation(p, "a_ndc"), clip: gl.getAttribLocation(p, "a_clip"),
      quad: gl.getAttribLocation(p, "a_quad") };
    for (const [k, name] of Object.entries(names)) loc[k] = gl.getUniformLocation(p, name);
    return { program: p, loc };
  }

  _meshBuffers() {
    if (this._meshVao) return this._meshVao;
    const gl = this.gl;
    const loc = this.meshProgram.loc;
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const clip = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, clip);
    gl.enableVertexAttribArray(loc.clip);
    gl.vertexAttribPointer(loc.clip, 4, gl.FLOAT, false, 0, 0);
    const quad = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    gl.enableVertexAttribArray(loc.quad);
    gl.vertexAttribPointer(loc.quad, 2, gl.FLOAT, false, 0, 0);
    const index = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, index);
    gl.bindVertexArray(null);
    this._meshVao = { vao, clip, quad, index };
    return this._meshVao;
  }

  /** Copy the video's current frame (or any image source) into the texture (row 0 of the video at v = 1). */
  upload(video) {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, true);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, video);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    this.videoW = video.videoWidth ?? video.width;
    this.videoH = video.videoHeight ?? video.height;
    this.hasFrame = true;
  }

  /**
   * Copy the video's current frame into a spare texture, kept aside until its metadata comes (a frame with content
   * boxes cannot be placed without it): {texture, width, height}; show it with `adopt`.
   */
  stash(video, spare = null) {
    const gl = this.gl;
    const texture = spare?.texture ?? createTexture(gl);
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, true);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, video);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    return { texture, width: video.videoWidth ?? video.width, height: video.videoHeight ?? video.height };
  }

  /** Draw a stashed frame from now on; returns the texture it replaces, as a spare for the next `stash`. */
  adopt(stashed) {
    const old = { texture: this.texture };
    this.texture = stashed.texture;
    this.videoW = stashed.width;
    this.videoH = stashed.height;
    this.hasFrame = true;
    return old;
  }

  /** Clear the layer: black for opaque/additive displays, transparent for alpha-blend. */
  begin(framebuffer, width, height, blendMode) {
    const gl = this.gl;
    gl.bindFramebuffer(gl.FRAMEBUFFER, framebuffer);
    gl.viewport(0, 0, width, height);
    gl.disable(gl.SCISSOR_TEST);
    gl.disable(gl.DEPTH_TEST);
    gl.disable(gl.BLEND);
    if (blendMode === "alpha-blend") gl.clearColor(0, 0, 0, 0);
    else gl.clearColor(0, 0, 0, 1);
    gl.clear(gl.COLOR_BUFFER_BIT);
  }

  /**
   * Draw one eye.
   * @param {{x, y, width, height}} viewport  the eye's viewport in the layer
   * @param {number} eyeIndex  0 = left half of the video, 1 = right half
   * @param {number} eyeCount  1 (mono: the whole frame) or 2 (side by side)
   * @param {Float32Array} reproject  4x4 from reprojection.js (or the identity)
   * @param {string} blendMode  the session's environmentBlendMode
   * @param {?{eye: number[], centre: number[], packed: number[]}} foveation  the frame's layout (frame.foveation),
   *   or null for a whole frame
   * @param {?{box: number[], video: number[], eyeW: number, eyeH: number}} placement  the eye's content box
   *   (viewport.js; eye and video pixels, top-left origin) or null for the whole eye
   * @param {?{clip: Float32Array, quad: Float32Array, indices: Uint16Array}} mesh  depth reprojection's mesh
   *   (depth_mesh.js) drawn instead of the quad (`reproject` then unused), or null
   */
  drawEye(viewport, eyeIndex, eyeCount, reproject, blendMode, foveation = null, placement = null, mesh = null) {
    if (!this.hasFrame) return;
    const gl = this.gl;
    const { program, loc } = mesh ? this.meshProgram : this.quadProgram;
    gl.viewport(viewport.x, viewport.y, viewport.width, viewport.height);
    gl.useProgram(program);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.uniform1i(loc.video, 0);
    const tw = 1 / (this.videoW || 1);
    const th = 1 / (this.videoH || 1);
    if (placement) {
      const [vx, vy, vw, vh] = placement.video;
      const u0 = vx * tw;
      const v0 = 1 - (vy + vh) * th; // the texture is uploaded flipped
      gl.uniform4f(loc.uvRect, u0, v0, vw * tw, vh * th);
      gl.uniform4f(loc.uvClamp, u0 + 0.5 * tw, v0 + 0.5 * th, u0 + (vw - 0.5) * tw, v0 + (vh - 0.5) * th);
      gl.uniform1i(loc.foveated, 0); // a viewport comes without foveation
      gl.uniform4f(loc.tag, -1, -1, -1, -1); // the server never places a box over the tag: nothing masked
    } else {
      const du = 1 / eyeCount;
      gl.uniform4f(loc.uvRect, eyeIndex * du, 0, du, 1);
      gl.uniform4f(loc.uvClamp, eyeIndex * du + 0.5 * tw, -1, (eyeIndex + 1) * du - 0.5 * tw, 2);
      gl.uniform1i(loc.foveated, foveation ? 1 : 0);
      if (foveation) {
        gl.uniform3f(loc.fovX, foveation.eye[0], foveation.centre[0], foveation.packed[0]);
        gl.uniform3f(loc.fovY, foveation.eye[1], foveation.centre[1], foveation.packed[1]);
      }
      const b = blockSidePx(this.videoH || 1);
      // the strip plus one block of margin: the codec smears its hard edges into the neighbouring pixels
      const tagU = this.videoW ? ((N_BLOCKS + 1) * b) / this.videoW : 0;
      const tagV = this.videoH ? (2 * b) / this.videoH : 0;
      gl.uniform4f(loc.tag, 0, 1 - tagV, tagU, 1);
    }
    gl.uniform1i(loc.key, blendMode === "alpha-blend" ? 1 : 0);
    if (mesh) {
      const m = this._meshBuffers();
      gl.bindVertexArray(m.vao);
      gl.bindBuffer(gl.ARRAY_BUFFER, m.clip);
      gl.bufferData(gl.ARRAY_BUFFER, mesh.clip, gl.DYNAMIC_DRAW);
      gl.bindBuffer(gl.ARRAY_BUFFER, m.quad);
      gl.bufferData(gl.ARRAY_BUFFER, mesh.quad, gl.DYNAMIC_DRAW);
      gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, mesh.indices, gl.DYNAMIC_DRAW);
      gl.drawElements(gl.TRIANGLES, mesh.indices.length, gl.UNSIGNED_SHORT, 0);
    } else {
      gl.uniformMatrix4fv(loc.reproject, false, reproject);
      if (placement) {
        const [x, y, w, h] = placement.box;
        const sx = w / placement.eyeW;
        const sy = h / placement.eyeH;
        gl.uniform4f(loc.box, (2 * x + w) / placement.eyeW - 1, 1 - (2 * y + h) / placement.eyeH, sx, sy);
      } else {
        gl.uniform4f(loc.box, 0, 0, 1, 1);
      }
      gl.bindVertexArray(this.vao);
      gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
    }
    gl.bindVertexArray(null);
  }

  /**
   * What was drawn in each viewport (call inside the XR frame callback, after drawing): the count and centroid
   * (x, y in px from the viewport's bottom-left) of non-black pixels, their mean colour, and the fraction of fully
   * transparent pixels (alpha 0).
   */
  readBack(viewports) {
    const gl = this.gl;
    return viewports.map((vp) => {
      const px = new Uint8Array(vp.width * vp.height * 4);
      gl.readPixels(vp.x, vp.y, vp.width, vp.height, gl.RGBA, gl.UNSIGNED_BYTE, px);
      let n = 0;
      let clear = 0;
      let sx = 0;
      let sy = 0;
      const sum = [0, 0, 0];
      for (let y = 0; y < vp.height; y++) {
        for (let x = 0; x < vp.width; x++) {
          const o = (y * vp.width + x) * 4;
          if (px[o + 3] === 0) clear++;
          if (px[o] + px[o + 1] + px[o + 2] > 60) {
            n++;
            sx += x;
            sy += y;
            sum[0] += px[o];
            sum[1] += px[o + 1];
            sum[2] += px[o + 2];
          }
        }
      }
      return {
        width: vp.width,
        height: vp.height,
        litPixels: n,
        transparentFraction: clear / (vp.width * vp.height),
        centroid: n ? [sx / n, sy / n] : null,
        meanRGB: n ? sum.map((s) => s / n) : null,
      };
    });
  }
}
