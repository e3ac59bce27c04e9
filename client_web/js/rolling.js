// Values over a sliding time window (ms on the client clock): medians and rates for the stats overlay.

export class RollingWindow {
  constructor(windowMs = 1000) {
    this.windowMs = windowMs;
    this.items = []; // [tMs, value]
  }

  push(tMs, value) {
    this.items.push([tMs, value]);
    this._trim(tMs);
  }

  _trim(nowMs) {
    const cutoff = nowMs - this.windowMs;
    let n = 0;
    while (n < this.items.length && this.items[n][0] < cutoff) n++;
    if (n) this.items.splice(0, n);
  }

  /** Median of the values in the window ending at `nowMs`, or null when there are none. */
  median(nowMs) {
    this._trim(nowMs);
    if (this.items.length === 0) return null;
    const v = this.items.map((x) => x[1]).sort((a, b) => a - b);
    const m = v.length >> 1;
    return v.length % 2 ? v[m] : (v[m - 1] + v[m]) / 2;
  }

  /** Sum of the values per second over the window ending at `nowMs`. */
  ratePerS(nowMs) {
    this._trim(nowMs);
    let s = 0;
    for (const [, v] of this.items) s += v;
    return (s * 1000) / this.windowMs;
  }

  clear() {
    this.items = [];
  }
}
