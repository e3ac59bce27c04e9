// The desktop head pose: mouse drag (or one-finger touch drag) turns the head, WASD moves in the horizontal plane,
// Q/E move down/up (two-finger touch drag moves forward/back). Pose in the WebXR frame (right-handed, +y up, the
// viewer looks down -z), metres; orientation [x, y, z, w] (scalar last).

import { fromAxisAngle, multiply, rotate } from "./quat.js";

const DEG = Math.PI / 180;

export class DesktopControl {
  /**
   * @param {HTMLElement} surface  the element that takes drags (the video)
   * @param {object} [opts] turnDegPerPx (0.25), speedMps (1.0), position [x, y, z] m, yawDeg, pitchDeg
   */
  constructor(surface, opts = {}) {
    this.turnDegPerPx = opts.turnDegPerPx ?? 0.25;
    this.speedMps = opts.speedMps ?? 1.0;
    this.position = (opts.position ?? [0, 0, 0]).slice();
    this.yawDeg = opts.yawDeg ?? 0;
    this.pitchDeg = opts.pitchDeg ?? 0;
    this.keys = new Set();
    this._drag = null;
    this._touch = null;
    this._lastMs = null;
    this.enabled = true;
    surface.addEventListener("pointerdown", (e) => {
      if (e.pointerType === "touch") return;
      this._drag = [e.clientX, e.clientY];
      surface.setPointerCapture?.(e.pointerId);
    });
    surface.addEventListener("pointermove", (e) => {
      if (!this._drag || e.pointerType === "touch") return;
      this.turn(e.clientX - this._drag[0], e.clientY - this._drag[1]);
      this._drag = [e.clientX, e.clientY];
    });
    const end = () => {
      this._drag = null;
    };
    surface.addEventListener("pointerup", end);
    surface.addEventListener("pointercancel", end);
    surface.addEventListener("touchstart", (e) => this._onTouch(e, true), { passive: false });
    surface.addEventListener("touchmove", (e) => this._onTouch(e, false), { passive: false });
    surface.addEventListener("touchend", () => (this._touch = null));
    window.addEventListener("keydown", (e) => {
      if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
      this.keys.add(e.key.toLowerCase());
    });
    window.addEventListener("keyup", (e) => this.keys.delete(e.key.toLowerCase()));
    window.addEventListener("blur", () => this.keys.clear());
  }

  _onTouch(e, start) {
    e.preventDefault();
    const pts = [...e.touches].map((t) => [t.clientX, t.clientY]);
    const mean = pts.reduce((a, p) => [a[0] + p[0] / pts.length, a[1] + p[1] / pts.length], [0, 0]);
    if (!start && this._touch && this._touch.n === pts.length) {
      const dx = mean[0] - this._touch.at[0];
      const dy = mean[1] - this._touch.at[1];
      if (pts.length === 1) this.turn(dx, dy);
      else this.move([0, 0, dy * 0.005]);
    }
    this._touch = { n: pts.length, at: mean };
  }

  /** Turn by a drag of (dx, dy) px: drag right looks right, drag down looks down. */
  turn(dxPx, dyPx) {
    this.yawDeg -= dxPx * this.turnDegPerPx;
    this.pitchDeg = Math.max(-89, Math.min(89, this.pitchDeg - dyPx * this.turnDegPerPx));
  }

  /** Move by `local` metres in the head's yaw frame ([right, up, back]). */
  move(local) {
    const q = fromAxisAngle([0, 1, 0], this.yawDeg * DEG);
    const d = rotate(q, local);
    for (let i = 0; i < 3; i++) this.position[i] += d[i];
  }

  get orientation() {
    return multiply(fromAxisAngle([0, 1, 0], this.yawDeg * DEG), fromAxisAngle([1, 0, 0], this.pitchDeg * DEG));
  }

  /** Advance by the keys held since the last call; returns {position, orientation}. */
  update(tMs) {
    const dtS = this._lastMs === null ? 0 : Math.min(0.1, (tMs - this._lastMs) / 1000);
    this._lastMs = tMs;
    const k = this.keys;
    const step = this.speedMps * dtS;
    const local = [0, 0, 0];
    if (k.has("w")) local[2] -= step;
    if (k.has("s")) local[2] += step;
    if (k.has("a")) local[0] -= step;
    if (k.has("d")) local[0] += step;
    if (k.has("e")) local[1] += step;
    if (k.has("q")) local[1] -= step;
    if (this.enabled && (local[0] || local[1] || local[2])) this.move(local);
    return { position: this.position.slice(), orientation: this.orientation };
  }
}
