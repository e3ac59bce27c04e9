// The HUD inside the headset: the stats overlay's figures and plots (plots.js) drawn on a 2D canvas, uploaded as a
// texture and drawn into the XR layer as a panel fixed to the head, 1 m ahead and a little below the line of
// sight, in both eyes (a real 3D panel: each eye sees it from its own position). Off by default; toggled by a
// controller's B or Y button (xr-standard button 5; the thumbstick press where there is none) or by the overlay.
//
// It only draws: poses, shown reports and the registration measurements never see it. The XR frame loop
// (xr_session.js) calls draw() once per XR frame, after the video.

import * as mat4 from "../node_modules/gl-matrix/esm/mat4.js";
import { createProgram, createQuad, createTexture } from "./gl_quad.js";
import { describeSettings } from "./graph_data.js";
import { drawGraphs } from "./plots.js";

/** The panel in the head's frame (WebXR axes: -z ahead, +y up), metres. */
export const HUD_DISTANCE_M = 1.0;
export const HUD_DROP_M = 0.28; // its centre this far below the eyes: from 3 to 27 deg down
export const HUD_WIDTH_M = 0.7; // 39 deg wide
export const HUD_HEIGHT_M = 0.7 / 1.5;
/** Canvas pixels (3:2 like the panel) and how often it is redrawn. */
const CANVAS_W = 960;
const CANVAS_H = 640;
const REDRAW_MS = 200;
/** The panel's background: opaque, so that it reads the same over any content. */
export const HUD_BACKGROUND = [14, 20, 38];

const VERTEX_SRC = `#version 300 es
in vec2 a_corner;           // -1..1
uniform mat4 u_mvp;
out vec2 v_uv;
void main() {
  gl_Position = u_mvp * vec4(a_corner, 0.0, 1.0);
  v_uv = vec2(a_corner.x * 0.5 + 0.5, 0.5 - a_corner.y * 0.5);
}`;

const FRAGMENT_SRC = `#version 300 es
precision mediump float;
in vec2 v_uv;
uniform sampler2D u_hud;
out vec4 o_color;
void main() { o_color = texture(u_hud, v_uv); }`;

function fmt(v, digits = 1, unit = "") {
  return v === null || v === undefined || !Number.isFinite(v) ? "–" : `${v.toFixed(digits)}${unit}`;
}

/** The panel's model matrix in the head's frame: centred HUD_DISTANCE_M ahead, HUD_DROP_M down, quad -1..1. */
export function hudModelMatrix() {
  const m = mat4.create();
  mat4.translate(m, m, [0, -HUD_DROP_M, -HUD_DISTANCE_M]);
  mat4.scale(m, m, [HUD_WIDTH_M / 2, HUD_HEIGHT_M / 2, 1]);
  return m;
}

export class XRHud {
  /** @param {object} app  the page (main.js): stats, graphs (GraphData), graphsNowMs() */
  constructor(app) {
    this.app = app;
    this.enabled = false;
    this.canvas = document.createElement("canvas");
    this.canvas.width = CANVAS_W;
    this.canvas.height = CANVAS_H;
    this.ctx2d = this.canvas.getContext("2d");
    this.gl = null;
    this.drawnAtMs = -Infinity;
    this.frames = 0; // XR frames it was drawn in
    this.toggles = 0;
    this._buttons = new Map(); // input source -> was its toggle button pressed
    this._readbacks = [];
    this._model = hudModelMatrix();
  }

  set(on) {
    this.enabled = Boolean(on);
  }

  toggle() {
    this.enabled = !this.enabled;
    this.toggles++;
    this.app.onHudToggled?.(this.enabled);
  }

  /** What the next XR frame has where the HUD goes in the first eye (see draw); resolves inside that frame. */
  readBack() {
    return new Promise((resolve, reject) => this._readbacks.push({ resolve, reject }));
  }

  cancelReadBacks(reason) {
    this._readbacks.splice(0).forEach((r) => r.reject(new Error(reason)));
  }

  _setup(gl) {
    const p = createProgram(gl, VERTEX_SRC, FRAGMENT_SRC, "HUD");
    this.program = p;
    this.loc = { corner: gl.getAttribLocation(p, "a_corner"), mvp: gl.getUniformLocation(p, "u_mvp"),
      hud: gl.getUniformLocation(p, "u_hud") };
    this.vao = createQuad(gl, this.loc.corner);
    this.texture = createTexture(gl);
    this.gl = gl;
    this.drawnAtMs = -Infinity;
  }

  /** A rising edge of a controller's HUD button toggles the HUD. */
  _pollButtons(session) {
    for (const source of session.inputSources ?? []) {
      const buttons = source.gamepad?.buttons;
      if (!buttons) continue;
      const button = buttons.length > 5 && buttons[5] ? buttons[5] : buttons[3];
      const pressed = Boolean(button && button.pressed);
      if (pressed && !this._buttons.get(source)) this.toggle();
      this._buttons.set(source, pressed);
    }
  }

  /** Redraw the panel's canvas: the headline figures, then the plots. */
  _paint(nowMs) {
    const ctx = this.ctx2d;
    const s = this.app.stats;
    const [r, g, b] = HUD_BACKGROUND;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = `rgb(${r}, ${g}, ${b})`;
    ctx.fillRect(0, 0, CANVAS_W, CANVAS_H);
    ctx.strokeStyle = "#5b8def";
    ctx.lineWidth = 4;
    ctx.strokeRect(2, 2, CANVAS_W - 4, CANVAS_H - 4);
    const font = 22;
    ctx.font = `${font}px system-ui, sans-serif`;
    ctx.fillStyle = "#f2f2f2";
    const mm = s.registrationErrorM === null ? null : s.registrationErrorM * 1000;
    const lines = [
      `vvcast · ${s.predictor ?? "?"} · ${fmt(s.fps)} fps · M2P ${fmt(s.m2pMs, 1, " ms")} · look-ahead ${fmt(s.lookAheadMs, 1, " ms")}`,
      `registration ${fmt(s.registrationErrorDeg, 2, "°")} ${fmt(mm, 1, " mm")} · ${fmt(s.bitrateKbps, 0, " kbit/s")} · ` +
        `RTT ${fmt(s.rttMs, 1, " ms")} · ${describeSettings(this.app.graphs.settings)}`,
    ];
    lines.forEach((text, i) => ctx.fillText(text, 14, 14 + font * (i + 1) * 1.25));
    const top = 14 + font * 2.5 + 10;
    drawGraphs(ctx, { x: 14, y: top, w: CANVAS_W - 28, h: CANVAS_H - top - 12 }, this.app.graphs, nowMs,
      { font: 17, gap: 8 });
  }

  /**
   * Draw the panel into the layer's framebuffer (bound by the caller) in every eye's viewport, and answer read-backs
   * (which also run while the HUD is off, to show it is absent).
   */
  draw(gl, frame, pose, layer) {
    this._pollButtons(frame.session);
    if (!this.enabled && !this._readbacks.length) return;
    if (this.gl !== gl) this._setup(gl);
    const views = pose.views.slice(0, 2);
    const head = pose.transform.matrix;
    const mvps = views.map((view) => {
      const m = mat4.create();
      mat4.invert(m, view.transform.matrix); // refSpace -> eye
      mat4.multiply(m, m, head); // head -> refSpace
      mat4.multiply(m, m, this._model); // panel -> head
      return mat4.multiply(mat4.create(), view.projectionMatrix, m);
    });
    if (this.enabled) {
      const now = this.app.graphsNowMs();
      const repaint = now - this.drawnAtMs >= REDRAW_MS;
      if (repaint) {
        this._paint(now);
        this.drawnAtMs = now;
      }
      gl.useProgram(this.program);
      gl.bindVertexArray(this.vao);
      gl.activeTexture(gl.TEXTURE0);
      gl.bindTexture(gl.TEXTURE_2D, this.texture);
      if (repaint) gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, this.canvas);
      gl.uniform1i(this.loc.hud, 0);
      gl.disable(gl.BLEND);
      views.forEach((view, i) => {
        const vp = layer.getViewport(view);
        if (!vp || vp.width === 0) return;
        gl.viewport(vp.x, vp.y, vp.width, vp.height);
        gl.uniformMatrix4fv(this.loc.mvp, false, mvps[i]);
        gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
      });
      gl.bindVertexArray(null);
      this.frames++;
    }
    if (this._readbacks.length) {
      const vp = layer.getViewport(views[0]);
      const result = { enabled: this.enabled, frames: this.frames, ...this._readRect(gl, vp, mvps[0]) };
      this._readbacks.splice(0).forEach((r) => r.resolve(result));
    }
  }

  /** The panel's rectangle in the first eye (px from the viewport's bottom-left) and what is drawn there. */
  _readRect(gl, vp, mvp) {
    let x0 = Infinity;
    let y0 = Infinity;
    let x1 = -Infinity;
    let y1 = -Infinity;
    for (const [cx, cy] of [[-1, -1], [1, -1], [-1, 1], [1, 1]]) {
      const c = [0, 1, 2, 3].map((r) => mvp[r] * cx + mvp[4 + r] * cy + mvp[12 + r]);
      const x = ((c[0] / c[3]) * 0.5 + 0.5) * vp.width;
      const y = ((c[1] / c[3]) * 0.5 + 0.5) * vp.height;
      x0 = Math.min(x0, x);
      x1 = Math.max(x1, x);
      y0 = Math.min(y0, y);
      y1 = Math.max(y1, y);
    }
    // a margin inside the edges (the projected corners are not pixel-exact), clipped to the viewport
    const mx = (x1 - x0) * 0.04;
    const my = (y1 - y0) * 0.04;
    const rx0 = Math.max(0, Math.ceil(x0 + mx));
    const ry0 = Math.max(0, Math.ceil(y0 + my));
    const rx1 = Math.min(vp.width, Math.floor(x1 - mx));
    const ry1 = Math.min(vp.height, Math.floor(y1 - my));
    const w = Math.max(0, rx1 - rx0);
    const h = Math.max(0, ry1 - ry0);
    const rect = [rx0, ry0, w, h];
    if (!w || !h) return { rect, pixels: 0, backgroundFraction: 0, checksum: 0 };
    const px = new Uint8Array(w * h * 4);
    gl.readPixels(vp.x + rx0, vp.y + ry0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const [br, bg, bb] = HUD_BACKGROUND;
    let background = 0;
    let checksum = 0;
    for (let i = 0; i < px.length; i += 4) {
      if (Math.abs(px[i] - br) <= 6 && Math.abs(px[i + 1] - bg) <= 6 && Math.abs(px[i + 2] - bb) <= 6) background++;
      checksum = (checksum * 31 + px[i] + 3 * px[i + 1] + 7 * px[i + 2]) >>> 0;
    }
    return { rect, pixels: w * h, backgroundFraction: background / (w * h), checksum };
  }
}
