// What the live graphs plot (the stats overlay's canvas, plots.js, and the XR HUD, hud.js): the last seconds of
// each measured quantity as time series on the page's clock (performance.now() ms). Only the page writes here,
// from what it measures anyway: recording changes nothing that is sent or measured.
//
// Per shown frame: M2P and its stages (pose -> encoder input, via the frame's server_ms and the clock offset;
// encoder input -> the frame presented to the page; and the display wait, presented -> shown), the look-ahead the
// server aimed with, the registration error. Per stats tick: frames per second, bitrate. Marks: gaps between shown
// frames longer than GAP_PERIODS frame periods, the time without a connection, and stream-settings changes.

export const WINDOW_MS = 10000;
/** A gap between two shown frames longer than this many frame periods is marked (a freeze the viewer sees). */
export const GAP_PERIODS = 3;

/** Samples [tMs, value] kept for `keepMs`; value is a number or an array of numbers (stacked stages). */
export class Series {
  constructor(keepMs = WINDOW_MS + 2000) {
    this.keepMs = keepMs;
    this.points = [];
  }

  push(tMs, value) {
    this.points.push([tMs, value]);
    this.trim(tMs);
  }

  trim(nowMs) {
    const cutoff = nowMs - this.keepMs;
    let n = 0;
    while (n < this.points.length && this.points[n][0] < cutoff) n++;
    if (n) this.points.splice(0, n);
  }

  last() {
    return this.points.length ? this.points[this.points.length - 1][1] : null;
  }

  clear() {
    this.points = [];
  }
}

/** Spans [t0Ms, t1Ms, label] (t1Ms null: still going on), kept like a Series. */
export class Marks {
  constructor(keepMs = WINDOW_MS + 2000) {
    this.keepMs = keepMs;
    this.items = [];
  }

  add(t0Ms, t1Ms = t0Ms, label = "") {
    this.items.push([t0Ms, t1Ms, label]);
  }

  open(t0Ms, label = "") {
    if (!this.isOpen()) this.items.push([t0Ms, null, label]);
  }

  close(t1Ms) {
    if (this.isOpen()) this.items[this.items.length - 1][1] = t1Ms;
  }

  isOpen() {
    return this.items.length > 0 && this.items[this.items.length - 1][1] === null;
  }

  trim(nowMs) {
    const cutoff = nowMs - this.keepMs;
    this.items = this.items.filter(([, t1]) => t1 === null || t1 >= cutoff);
  }
}

function finite(v) {
  return typeof v === "number" && Number.isFinite(v);
}

/** The stream settings a change of which is marked: `welcome`'s, then `stats.quality`'s (the bitrate is plotted). */
export const SETTING_KEYS = ["width", "height", "fps", "scale", "codec"];

/** A short text of the stream settings: "640x480 · 30 fps · vp8 · scale 0.8". */
export function describeSettings(settings) {
  if (!settings) return "";
  const parts = [];
  if (settings.width && settings.height) parts.push(`${settings.width}x${settings.height}`);
  if (finite(settings.fps)) parts.push(`${Math.round(settings.fps * 100) / 100} fps`);
  if (settings.codec) parts.push(settings.codec);
  if (finite(settings.scale) && settings.scale !== 1) parts.push(`scale ${Math.round(settings.scale * 100) / 100}`);
  return parts.join(" · ");
}

export class GraphData {
  constructor() {
    this.series = {
      stages: new Series(), // [pose -> encoder, encoder -> presented, display wait] ms
      m2p: new Series(),
      lookahead: new Series(),
      regDeg: new Series(),
      regMm: new Series(),
      fps: new Series(),
      bitrate: new Series(), // received, from getStats
      serverBitrate: new Series(), // the server's stats.bitrate_kbps
      targetBitrate: new Series(), // a bitrate the quality controller set, when stats.quality has one
    };
    this.gaps = new Marks();
    this.offline = new Marks();
    this.settingChanges = new Marks();
    this.settings = null; // the current stream settings (SETTING_KEYS): welcome's, updated by stats.quality
    this.qualityReported = false; // the server sent stats.quality at least once
    this.qualityReason = null; // why its quality controller last changed something (stats.quality.reason)
    this.framePeriodMs = 1000 / 30;
    this.lastShownMs = null;
    this.framesRecorded = 0;
  }

  /** A new session: its settings from `welcome`; frame times start again. */
  onWelcome(welcome, nowMs) {
    const s = { width: welcome.width, height: welcome.height, fps: welcome.fps, codec: welcome.codec };
    if (finite(welcome.fps) && welcome.fps > 0) this.framePeriodMs = 1000 / welcome.fps;
    this.setSettings(s, nowMs);
    this.lastShownMs = null;
  }

  setSettings(settings, nowMs) {
    const before = describeSettings(this.settings);
    const picked = Object.fromEntries(SETTING_KEYS.filter((k) => settings[k] !== undefined).map((k) => [k, settings[k]]));
    this.settings = { ...(this.settings ?? {}), ...picked };
    const after = describeSettings(this.settings);
    if (before && after !== before) this.settingChanges.add(nowMs, nowMs, after);
  }

  /** The server's `stats`: its bitrate, and the stream settings when its quality controller reports them. */
  onStats(msg, nowMs) {
    if (finite(msg.bitrate_kbps)) this.series.serverBitrate.push(nowMs, msg.bitrate_kbps);
    const q = msg.quality;
    if (q && typeof q === "object") {
      this.qualityReported = true;
      this.setSettings(q, nowMs);
      if (typeof q.reason === "string" && q.reason) this.qualityReason = q.reason;
      if (finite(q.bitrate_kbps)) this.series.targetBitrate.push(nowMs, q.bitrate_kbps);
      if (finite(q.fps) && q.fps > 0) this.framePeriodMs = 1000 / q.fps;
    }
  }

  /**
   * One shown frame: `shownMs` its display time, `meta` its `frame` message (or null), `presentedMs` when the page
   * got it (null when unknown), `clockOffsetMs` client minus server clock (null before the first pong),
   * `reg` {deg, m} or null.
   */
  onShown({ shownMs, meta, presentedMs = null, clockOffsetMs = null, reg = null }) {
    this.framesRecorded++;
    if (this.lastShownMs !== null && shownMs - this.lastShownMs > GAP_PERIODS * this.framePeriodMs) {
      this.gaps.add(this.lastShownMs, shownMs, `${Math.round(shownMs - this.lastShownMs)} ms`);
    }
    this.lastShownMs = Math.max(shownMs, this.lastShownMs ?? -Infinity);
    if (reg) {
      if (finite(reg.deg)) this.series.regDeg.push(shownMs, reg.deg);
      if (finite(reg.m)) this.series.regMm.push(shownMs, reg.m * 1000);
    }
    if (!meta || !finite(meta.pose_t_ms)) return;
    const m2p = shownMs - meta.pose_t_ms;
    this.series.m2p.push(shownMs, m2p);
    if (finite(meta.lookahead_ms)) this.series.lookahead.push(shownMs, meta.lookahead_ms);
    if (finite(meta.server_ms) && finite(clockOffsetMs)) {
      const encoderIn = meta.server_ms + clockOffsetMs;
      const presented = finite(presentedMs) ? Math.min(Math.max(presentedMs, encoderIn), shownMs) : shownMs;
      this.series.stages.push(shownMs, [
        Math.max(0, encoderIn - meta.pose_t_ms),
        Math.max(0, presented - encoderIn),
        Math.max(0, shownMs - presented),
      ]);
    }
  }

  /** The periodic tick (the page's stats refresh): frames per second, bitrate, whether connected. */
  onTick(nowMs, { fps, bitrateKbps, connected }) {
    if (finite(fps)) this.series.fps.push(nowMs, fps);
    if (finite(bitrateKbps)) this.series.bitrate.push(nowMs, bitrateKbps);
    if (connected) this.offline.close(nowMs);
    else this.offline.open(nowMs, "no connection");
    for (const s of Object.values(this.series)) s.trim(nowMs);
    this.gaps.trim(nowMs);
    this.offline.trim(nowMs);
    this.settingChanges.trim(nowMs);
  }
}
