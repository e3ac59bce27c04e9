// Rolling plots of the live graphs (graph_data.js) on a 2D canvas: plain canvas drawing, no library. The stats
// overlay draws them on its own canvas; the XR HUD (hud.js) draws the same ones on the canvas it puts in the
// headset. Time runs left to right over the last WINDOW_MS, now at the right edge.

import { describeSettings, WINDOW_MS } from "./graph_data.js";

export const COLOURS = {
  poseToEncoder: "#5b8def",
  encoderToShown: "#f0a04b",
  displayWait: "#6cc36c",
  m2p: "#f2f2f2",
  lookahead: "#6cc36c",
  angle: "#ff6b6b",
  position: "#ff9ec4",
  fps: "#f2f2f2",
  gap: "rgba(255, 70, 70, 0.55)",
  offline: "rgba(160, 160, 160, 0.35)",
  bitrate: "#b48cff",
  serverBitrate: "#7fd4ff",
  target: "#ffd166",
  change: "#ffd166",
  grid: "rgba(255, 255, 255, 0.18)",
  text: "#dddddd",
  dim: "#999999",
  panel: "rgba(255, 255, 255, 0.05)",
};

/** The plots, top to bottom: each a title, its lines (series name, colour, label) and how to draw them. */
export const PLOTS = [
  {
    id: "m2p",
    title: "M2P, ms",
    stacked: {
      series: "stages",
      parts: [
        ["pose→enc", COLOURS.poseToEncoder],
        ["enc→shown", COLOURS.encoderToShown],
        ["display", COLOURS.displayWait],
      ],
    },
    lines: [["m2p", COLOURS.m2p, "M2P"]],
  },
  { id: "lookahead", title: "look-ahead vs M2P, ms", lines: [["lookahead", COLOURS.lookahead, "look-ahead"], ["m2p", COLOURS.m2p, "M2P"]] },
  { id: "angle", title: "registration error, °", lines: [["regDeg", COLOURS.angle, "angle"]] },
  { id: "position", title: "registration error, mm", lines: [["regMm", COLOURS.position, "position"]] },
  { id: "fps", title: "frames per second", lines: [["fps", COLOURS.fps, "shown"]], marks: ["offline", "gaps"], minTop: 35 },
  {
    id: "bitrate",
    title: "bitrate, kbit/s",
    lines: [
      ["bitrate", COLOURS.bitrate, "received"],
      ["serverBitrate", COLOURS.serverBitrate, "sent"],
      ["targetBitrate", COLOURS.target, "target"],
    ],
  },
  { id: "settings", title: "stream settings", settings: true },
];

function niceTop(v) {
  if (!(v > 0)) return 1;
  const p = 10 ** Math.floor(Math.log10(v));
  for (const m of [1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10]) if (m * p >= v) return m * p;
  return 10 * p;
}

function fmt(v) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "–";
  const a = Math.abs(v);
  return a >= 100 ? v.toFixed(0) : a >= 10 ? v.toFixed(1) : v.toFixed(2);
}

function visible(points, t0) {
  let i = points.length;
  while (i > 0 && points[i - 1][0] >= t0) i--;
  return i > 0 ? points.slice(i - 1) : points.slice(); // one point before the window, so lines reach the edge
}

/** Where each plot of PLOTS goes in `box` ({x, y, w, h}): {id: {x, y, w, h}}, and each one's plotting area. */
export function graphLayout(box, style = {}) {
  const font = style.font ?? 10;
  const gap = style.gap ?? Math.round(font * 0.6);
  const settingsH = Math.round(font * 3.8);
  const plotH = (box.h - settingsH - gap * (PLOTS.length - 1)) / (PLOTS.length - 1);
  const head = Math.round(font * 1.35);
  const out = {};
  let y = box.y;
  for (const spec of PLOTS) {
    const h = spec.settings ? settingsH : plotH;
    out[spec.id] = { x: box.x, y, w: box.w, h, area: { x: box.x, y: y + head, w: box.w, h: Math.max(4, h - head) } };
    y += h + gap;
  }
  return out;
}

/**
 * Draw every plot of PLOTS into the box (x, y, w, h) of `ctx`, from `data` (a GraphData), now at `nowMs`.
 * `style`: {font (px), gap (px between plots), windowMs}.
 */
export function drawGraphs(ctx, box, data, nowMs, style = {}) {
  const layout = graphLayout(box, style);
  for (const spec of PLOTS) drawPlot(ctx, layout[spec.id], spec, data, nowMs, style);
}

/** One plot (a spec of PLOTS) in `box`. */
export function drawPlot(ctx, box, spec, data, nowMs, style = {}) {
  const font = style.font ?? 10;
  const windowMs = style.windowMs ?? WINDOW_MS;
  const t0 = nowMs - windowMs;
  const head = Math.round(font * 1.35);
  const area = { x: box.x, y: box.y + head, w: box.w, h: Math.max(4, box.h - head) };
  // the point just before the window is drawn at the left edge (so that lines reach it)
  const tx = (t) => area.x + Math.max(0, Math.min(1, (t - t0) / windowMs)) * area.w;
  ctx.save();
  ctx.font = `${font}px system-ui, sans-serif`;
  ctx.textBaseline = "alphabetic";
  ctx.fillStyle = COLOURS.panel;
  ctx.fillRect(area.x, area.y, area.w, area.h);

  // the header: title, then each line's newest value in its colour
  ctx.fillStyle = COLOURS.text;
  ctx.fillText(spec.title, box.x, box.y + font);
  let hx = box.x + ctx.measureText(spec.title).width + font * 0.8;
  const legend = (label, colour, value) => {
    const text = value === undefined ? label : `${label} ${fmt(value)}`;
    ctx.fillStyle = colour;
    ctx.fillRect(hx, box.y + font * 0.25, font * 0.7, font * 0.7);
    ctx.fillStyle = COLOURS.text;
    ctx.fillText(text, hx + font * 0.9, box.y + font);
    hx += ctx.measureText(text).width + font * 1.6;
  };

  if (spec.settings) {
    drawSettings(ctx, area, data, t0, tx, font);
    ctx.restore();
    return;
  }

  // the y range: 0 to a round number above the largest visible value
  const stacked = spec.stacked ? visible(data.series[spec.stacked.series].points, t0) : [];
  const lines = (spec.lines ?? [])
    .map(([name, colour, label]) => ({ colour, label, points: visible(data.series[name].points, t0), series: data.series[name] }))
    .filter((l, i) => l.points.length || i === 0);
  let top = spec.minTop ?? 0;
  for (const [, parts] of stacked) top = Math.max(top, parts.reduce((a, b) => a + b, 0));
  for (const l of lines) for (const [, v] of l.points) if (Number.isFinite(v)) top = Math.max(top, v);
  top = niceTop(top * 1.05);
  const ty = (v) => area.y + area.h - (Math.max(0, Math.min(v, top)) / top) * area.h;

  ctx.strokeStyle = COLOURS.grid;
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(area.x, ty(top / 2) + 0.5);
  ctx.lineTo(area.x + area.w, ty(top / 2) + 0.5);
  ctx.stroke();
  ctx.fillStyle = COLOURS.dim;
  ctx.textAlign = "right";
  ctx.fillText(Number.isInteger(top) ? String(top) : fmt(top), area.x + area.w - 2, area.y + font);
  ctx.textAlign = "left";

  for (const name of spec.marks ?? []) {
    ctx.fillStyle = name === "gaps" ? COLOURS.gap : COLOURS.offline;
    for (const [a, b] of data[name].items) {
      const x0 = tx(a);
      const x1 = tx(b ?? nowMs);
      if (x1 < area.x) continue;
      ctx.fillRect(Math.max(area.x, x0), area.y, Math.max(2, x1 - Math.max(area.x, x0)), area.h);
    }
  }

  if (spec.stacked) {
    const parts = spec.stacked.parts;
    const last = data.series[spec.stacked.series].last();
    for (let k = parts.length - 1; k >= 0; k--) {
      // part k's top edge is the sum of parts 0..k; filled down to the axis, drawn back to front
      if (stacked.length) {
        ctx.fillStyle = parts[k][1];
        ctx.beginPath();
        ctx.moveTo(tx(stacked[0][0]), ty(0));
        for (const [t, v] of stacked) ctx.lineTo(tx(t), ty(v.slice(0, k + 1).reduce((a, b) => a + b, 0)));
        ctx.lineTo(tx(stacked[stacked.length - 1][0]), ty(0));
        ctx.closePath();
        ctx.fill();
      }
    }
    parts.forEach(([label, colour], k) => legend(label, colour, last ? last[k] : null));
  }
  for (const l of lines) {
    if (l.points.length) {
      ctx.strokeStyle = l.colour;
      ctx.lineWidth = Math.max(1, font / 8);
      ctx.beginPath();
      l.points.forEach(([t, v], i) => (i ? ctx.lineTo(tx(t), ty(v)) : ctx.moveTo(tx(t), ty(v))));
      ctx.stroke();
    }
    legend(l.label, l.colour, l.series.last());
  }
  if (spec.marks?.includes("gaps")) {
    const n = data.gaps.items.filter(([, b]) => b >= t0).length;
    if (n) legend(`gaps > ${data.framePeriodMs ? Math.round(3 * data.framePeriodMs) : "?"} ms: ${n}`, COLOURS.gap);
  }
  ctx.restore();
}

function drawSettings(ctx, area, data, t0, tx, font) {
  ctx.fillStyle = COLOURS.change;
  for (const [t] of data.settingChanges.items) {
    if (t >= t0) ctx.fillRect(tx(t) - 1, area.y, 2, area.h);
  }
  ctx.fillStyle = COLOURS.text;
  const now = describeSettings(data.settings) || "–";
  ctx.fillText(now, area.x + 4, area.y + font * 1.2);
  ctx.fillStyle = COLOURS.dim;
  const changes = data.settingChanges.items.filter(([t]) => t >= t0).length;
  const note = data.qualityReported
    ? `${changes} change${changes === 1 ? "" : "s"} in ${Math.round(WINDOW_MS / 1000)} s (marked)` +
      (data.qualityReason ? ` · last: ${data.qualityReason}` : "")
    : "fixed: the server reports no quality controller";
  ctx.fillText(note, area.x + 4, area.y + font * 2.4);
}
