// Unit tests of the live graphs' data (client_web/js/graph_data.js): M2P split into its stages, gaps, settings.
import assert from "node:assert/strict";
import { test } from "node:test";

import { describeSettings, GAP_PERIODS, GraphData, Series, WINDOW_MS } from "../../../client_web/js/graph_data.js";

const meta = (poseT, serverMs, lookahead = 30) => ({ pose_t_ms: poseT, server_ms: serverMs, lookahead_ms: lookahead });

test("a shown frame's M2P splits into pose -> encoder, encoder -> presented and the display wait", () => {
  const g = new GraphData();
  g.onWelcome({ width: 640, height: 480, fps: 30, codec: "vp8" }, 0);
  // client clock = server clock + 1000: pose at 100, encoder input at 120 (server -880), presented 150, shown 160
  g.onShown({ shownMs: 160, meta: meta(100, -880), presentedMs: 150, clockOffsetMs: 1000, reg: { deg: 0.5, m: 0.002 } });
  assert.deepEqual(g.series.stages.last(), [20, 30, 10]);
  assert.equal(g.series.m2p.last(), 60);
  assert.equal(g.series.lookahead.last(), 30);
  assert.equal(g.series.regDeg.last(), 0.5);
  assert.equal(g.series.regMm.last(), 2);
  // no clock offset yet: M2P but no split; a presentation time outside encoder..shown is clamped into it
  g.onShown({ shownMs: 200, meta: meta(150, 0), clockOffsetMs: null });
  assert.equal(g.series.m2p.last(), 50);
  assert.equal(g.series.stages.points.length, 1);
  g.onShown({ shownMs: 230, meta: meta(200, -790), presentedMs: 400, clockOffsetMs: 1000 });
  assert.deepEqual(g.series.stages.last(), [10, 20, 0]);
});

test("gaps longer than GAP_PERIODS frame periods are marked; ticks keep the last WINDOW_MS", () => {
  const g = new GraphData();
  g.onWelcome({ width: 640, height: 480, fps: 30, codec: "vp8" }, 0);
  let t = 1000;
  for (let i = 0; i < 10; i++) g.onShown({ shownMs: (t += 33.3), meta: null });
  assert.equal(g.gaps.items.length, 0);
  g.onShown({ shownMs: (t += (GAP_PERIODS + 1) * 33.4), meta: null });
  assert.equal(g.gaps.items.length, 1);
  assert.ok(Math.abs(g.gaps.items[0][1] - g.gaps.items[0][0] - (GAP_PERIODS + 1) * 33.4) < 1e-6);
  g.onTick(2000, { fps: 29.5, bitrateKbps: 1200, connected: true });
  g.onTick(2250, { fps: 30, bitrateKbps: null, connected: false });
  assert.ok(g.offline.isOpen());
  g.onTick(2500, { fps: 30, bitrateKbps: 1300, connected: true });
  assert.deepEqual(g.offline.items, [[2250, 2500, "no connection"]]);
  assert.deepEqual(g.series.bitrate.points.map((p) => p[1]), [1200, 1300]);
  g.onTick(2500 + WINDOW_MS + 5000, { fps: 0, connected: true });
  assert.equal(g.series.bitrate.points.length, 0);
  assert.equal(g.gaps.items.length, 0);
});

test("stream settings: welcome's, then stats.quality changes are marked and a target bitrate is plotted", () => {
  const g = new GraphData();
  g.onWelcome({ width: 640, height: 480, fps: 30, codec: "vp8" }, 0);
  assert.equal(describeSettings(g.settings), "640x480 · 30 fps · vp8");
  g.onStats({ bitrate_kbps: 900 }, 100);
  assert.equal(g.qualityReported, false);
  assert.equal(g.series.serverBitrate.last(), 900);
  // stats.quality as server/stream/quality.py sends it: a bitrate step is plotted, not marked; a size step is marked
  const q = (w, h, scale, kbps, reason) => ({ scale, width: w, height: h, fps: 30, bitrate_kbps: kbps, reason,
    changes: 0, adapt: true, asked: { width: 640, height: 480 }, measured: { fps: 29.9 } });
  g.onStats({ bitrate_kbps: 900, quality: q(640, 480, 1, 2500, "start") }, 1100);
  g.onStats({ bitrate_kbps: 900, quality: q(640, 480, 1, 2300, "loss 12%") }, 2100);
  g.onStats({ bitrate_kbps: 900, quality: q(480, 360, 0.75, 2300, "render 31 ms over budget") }, 3100);
  assert.equal(g.qualityReported, true);
  assert.deepEqual(g.settingChanges.items.map((m) => m[0]), [3100]);
  assert.equal(g.settingChanges.items[0][2], "480x360 · 30 fps · vp8 · scale 0.75");
  assert.equal(g.qualityReason, "render 31 ms over budget");
  assert.deepEqual(g.series.targetBitrate.points.map((p) => p[1]), [2500, 2300, 2300]);
});

test("a Series keeps only its window", () => {
  const s = new Series(100);
  [0, 50, 120, 160].forEach((t) => s.push(t, t));
  assert.deepEqual(s.points.map((p) => p[0]), [120, 160]);
});

test("the plots tile their box and draw inside it (a recording 2D context)", async () => {
  const { drawGraphs, graphLayout, PLOTS } = await import("../../../client_web/js/plots.js");
  const box = { x: 10, y: 20, w: 380, h: 360 };
  const layout = graphLayout(box, { font: 10 });
  const ids = PLOTS.map((p) => p.id);
  assert.deepEqual(Object.keys(layout), ids);
  for (let i = 1; i < ids.length; i++) assert.ok(layout[ids[i]].y >= layout[ids[i - 1]].y + layout[ids[i - 1]].h);
  const lastBox = layout[ids[ids.length - 1]];
  assert.ok(Math.abs(lastBox.y + lastBox.h - (box.y + box.h)) < 1e-6);

  const g = new GraphData();
  g.onWelcome({ width: 640, height: 480, fps: 30, codec: "vp8" }, 0);
  for (let i = 0; i < 400; i++) {
    const t = 1000 + i * 33.3;
    g.onShown({ shownMs: t, meta: meta(t - 40, t - 10 - 1000, 35), presentedMs: t - 2, clockOffsetMs: 1000, reg: { deg: 1, m: 0.003 } });
    if (i % 8 === 0) g.onTick(t, { fps: 30, bitrateKbps: 1000 + i, connected: true });
  }
  const points = [];
  const calls = {};
  const ctx = new Proxy(
    { measureText: (text) => ({ width: 5 * text.length }) },
    {
      get(target, name) {
        if (name in target) return target[name];
        return (...args) => {
          calls[name] = (calls[name] ?? 0) + 1;
          if (["moveTo", "lineTo", "fillRect", "fillText"].includes(name)) {
            const [x, y] = name === "fillText" ? args.slice(1) : args;
            points.push([name, x, y]);
          }
        };
      },
      set() {
        return true;
      },
    },
  );
  drawGraphs(ctx, box, g, 1000 + 400 * 33.3, { font: 10 });
  assert.ok(calls.lineTo > 300 && calls.fill >= 3 && calls.stroke >= 6, JSON.stringify(calls));
  for (const [name, x, y] of points) {
    if (name === "fillText") continue; // text may run past the right edge (legends are clipped by the canvas)
    assert.ok(x >= box.x - 1e-6 && x <= box.x + box.w + 1e-6 && y >= box.y - 1e-6 && y <= box.y + box.h + 1e-6,
      `${name} at ${x}, ${y} is outside the box`);
  }
});
