// Draws the server's side-by-side stereo video into the XR WebGL layer: each eye's half as a textured quad,
// optionally reprojected (reprojection.js) from the pose the frame was rendered for to the current pose.
// Blend modes: opaque (VR) shows black as black; additive (HoloLens) shows black as transparent by itself;
// alpha-blend (passthrough AR) keys out the black background into alpha. The tag strip (docs/frametag.md) is
// masked so it never shows in the headset. A foveated frame (docs/foveation.md: each eye's centre at full density,
// its periphery packed at 1/ratio) is unpacked here: each eye pixel samples the packed image where the layout the
// frame's metadata names (frame.foveation) put it.

import { blockSidePx, N_BLOCKS } from "./frametag.js";
import { createProgram, createQuad, createTexture } from "./gl_quad.js";

const VERTEX_SRC = `#version 300 es
in vec2 a_ndc;
uniform mat4 u_reproject;   // rendered image NDC -> current eye clip space (identity: no reprojection)
out vec2 v_eye;              // 0..1 across the rendered eye image, y up
void main() {
  vec4 c = u_reproject * vec4(a_ndc, 1.0, 1.0);
  gl_Position = vec4(c.xy, 0.0, c.w);
  v_eye = a_ndc * 0.5 + 0.5;
}`;

const FRAGMENT_SRC = `#version 300 es
precision highp float;       // pixel-exact sampling of eyes up to a few thousand pixels wide
in vec2 v_eye;
uniform sampler2D u_video;
uniform vec4 u_uv_rect;      // u0, v0, du, dv of this eye's part of the texture
uniform vec2 u_texel;        // 1 / the texture's size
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
  // never sample across into the other eye's half
  v_uv.x = clamp(v_uv.x, u_uv_rect.x + 0.5 * u_texel.x, u_uv_rect.x + u_uv_rect.z - 0.5 * u_texel.x);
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
    const p = createProgram(gl, VERTEX_SRC, FRAGMENT_SRC, "video");
    this.program = p;
    this.loc = {
      ndc: gl.getAttribLocation(p, "a_ndc"),
      reproject: gl.getUniformLocation(p, "u_reproject"),
      uvRect: gl.getUniformLocation(p, "u_uv_rect"),
      texel: gl.getUniformLocation(p, "u_texel"),
      foveated: gl.getUniformLocation(p, "u_foveated"),
      fovX: gl.getUniformLocation(p, "u_fov_x"),
      fovY: gl.getUniformLocation(p, "u_fov_y"),
      video: gl.getUniformLocation(p, "u_video"),
      key: gl.getUniformLocation(p, "u_key_black"),
      tag: gl.getUniformLocation(p, "u_tag_rect"),
    };
    this.vao = createQuad(gl, this.loc.ndc);
    this.texture = createTexture(gl);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, 1, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array([0, 0, 0, 255]));
    this.hasFrame = false;
    this.videoW = 0;
    this.videoH = 0;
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
   */
  drawEye(viewport, eyeIndex, eyeCount, reproject, blendMode, foveation = null) {
    if (!this.hasFrame) return;
    const gl = this.gl;
    gl.viewport(viewport.x, viewport.y, viewport.width, viewport.height);
    gl.useProgram(this.program);
    gl.bindVertexArray(this.vao);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.uniform1i(this.loc.video, 0);
    gl.uniformMatrix4fv(this.loc.reproject, false, reproject);
    const du = 1 / eyeCount;
    gl.uniform4f(this.loc.uvRect, eyeIndex * du, 0, du, 1);
    gl.uniform2f(this.loc.texel, 1 / (this.videoW || 1), 1 / (this.videoH || 1));
    gl.uniform1i(this.loc.foveated, foveation ? 1 : 0);
    if (foveation) {
      gl.uniform3f(this.loc.fovX, foveation.eye[0], foveation.centre[0], foveation.packed[0]);
      gl.uniform3f(this.loc.fovY, foveation.eye[1], foveation.centre[1], foveation.packed[1]);
    }
    const b = blockSidePx(this.videoH || 1);
    // the strip plus one block of margin: the codec smears its hard edges into the neighbouring pixels
    const tagU = this.videoW ? ((N_BLOCKS + 1) * b) / this.videoW : 0;
    const tagV = this.videoH ? (2 * b) / this.videoH : 0;
    gl.uniform4f(this.loc.tag, 0, 1 - tagV, tagU, 1);
    gl.uniform1i(this.loc.key, blendMode === "alpha-blend" ? 1 : 0);
    gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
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
