// Recent head poses by client time, for the registration error estimate: "where was the head when this frame was
// displayed?" Positions in m, orientations [x, y, z, w], times in ms on the client clock (performance.now()).

import { lerp3, slerp } from "./quat.js";

export class PoseHistory {
  constructor(keepMs = 3000) {
    this.keepMs = keepMs;
    this.items = []; // {tMs, position, orientation}, increasing tMs
  }

  add(tMs, position, orientation) {
    const last = this.items[this.items.length - 1];
    if (last && tMs <= last.tMs) return;
    this.items.push({ tMs, position, orientation });
    const cutoff = tMs - this.keepMs;
    let drop = 0;
    while (drop < this.items.length - 2 && this.items[drop].tMs < cutoff) drop++;
    if (drop > 0) this.items.splice(0, drop);
  }

  /** The pose at `tMs` (interpolated; the newest pose when `tMs` is later, null when it is older than kept). */
  at(tMs) {
    const it = this.items;
    if (it.length === 0 || tMs < it[0].tMs) return null;
    const last = it[it.length - 1];
    if (tMs >= last.tMs) return { position: last.position, orientation: last.orientation };
    let lo = 0;
    let hi = it.length - 1;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (it[mid].tMs <= tMs) lo = mid;
      else hi = mid;
    }
    const a = it[lo];
    const b = it[hi];
    const u = (tMs - a.tMs) / (b.tMs - a.tMs);
    return { position: lerp3(a.position, b.position, u), orientation: slerp(a.orientation, b.orientation, u) };
  }
}

/** Frame metadata (`frame` messages) by frame number, keeping the newest `keep`. */
export class FrameMetaStore {
  constructor(keep = 600) {
    this.keep = keep;
    this.map = new Map();
  }

  add(meta) {
    this.map.set(meta.frame, meta);
    if (this.map.size > this.keep) this.map.delete(this.map.keys().next().value);
  }

  get(frame) {
    return this.map.get(frame) ?? null;
  }

  clear() {
    this.map.clear();
  }
}
