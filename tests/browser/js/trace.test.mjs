// Unit tests of the page's HoloLens raw trace writer and reader (client_web/js/trace.js).
import assert from "node:assert/strict";
import { test } from "node:test";

import {
  DOTNET_TICKS_AT_UNIX_EPOCH, parseTrace, ticksToUnixMs, TraceFormatError, TracePlayer, TraceRecorder,
  unixMsToTicks,
} from "../../../client_web/js/trace.js";
import { angleBetweenDeg, fromAxisAngle } from "../../../client_web/js/quat.js";

test(".NET ticks: the Unix epoch, a recorded HoloLens timestamp, sub-ms resolution", () => {
  assert.equal(unixMsToTicks(0), DOTNET_TICKS_AT_UNIX_EPOCH);
  // 637231069485244909 ticks (1.csv's first row) = 2020-04-21T23:02:28.5244909Z
  const ms = ticksToUnixMs(637231069485244909n);
  assert.equal(new Date(ms).toISOString(), "2020-04-21T23:02:28.524Z");
  const err = unixMsToTicks(ms) - 637231069485244909n; // a double holds today's Unix ms to ~0.25 us
  assert.ok(err >= -3n && err <= 3n, `round trip off by ${err} ticks`);
  assert.equal(unixMsToTicks(1700000000000.25) - unixMsToTicks(1700000000000), 2500n);
});

test("recorded WebXR poses come back from the CSV unchanged (Unity in the file)", () => {
  const rec = new TraceRecorder();
  const t0 = Date.UTC(2026, 11, 12, 8, 0, 0);
  const poses = [];
  for (let i = 0; i < 50; i++) {
    const p = [0.01 * i, 1.6 + 0.001 * i, -0.02 * i];
    const q = fromAxisAngle([0, 1, 0], 0.01 * i);
    poses.push([p, q]);
    assert.ok(rec.add(t0 + i * 16.6667, p, q));
  }
  assert.equal(rec.add(t0, [0, 0, 0], [0, 0, 0, 1]), false, "a pose not after the last one is dropped");
  const csv = rec.toCSV();
  const lines = csv.trimEnd().split("\n");
  assert.equal(lines[0], "timestamp,x,y,z,qx,qy,qz,qw");
  assert.equal(lines.length, 51);
  const first = lines[2].split(", ");
  assert.equal(first.length, 8);
  assert.match(first[0], /^63\d{16}$/);
  assert.equal(Number(first[3]), 0.02, "z is mirrored into Unity's +z forward");
  const back = parseTrace(csv, "rec.csv");
  assert.equal(back.length, 50);
  back.forEach((s, i) => {
    assert.ok(Math.abs(s.tMs - i * 16.6667) < 1e-3, `t ${s.tMs}`);
    s.position.forEach((v, k) => assert.ok(Math.abs(v - poses[i][0][k]) < 1e-12));
    assert.ok(angleBetweenDeg(s.orientation, poses[i][1]) < 1e-5);
  });
});

test("bad traces are refused with the line and the reason", () => {
  const bad = (text, line, re) => {
    assert.throws(() => parseTrace(text, "x.csv"), (e) => {
      assert.ok(e instanceof TraceFormatError, e.message);
      assert.equal(e.line, line, e.message);
      assert.match(e.message, re);
      assert.match(e.message, /^x\.csv: line \d+: /);
      return true;
    });
  };
  const head = "timestamp,x,y,z,qx,qy,qz,qw\n";
  const row = (t, qw = 1) => `${t}, 0, 0, 0, 0, 0, 0, ${qw}\n`;
  bad("time,x\n" + row(1), 1, /header/);
  bad(head + row(637231069485244909n) + "637231069485244919, 0, 0\n", 3, /8 comma-separated fields/);
  bad(head + row(637231069485244909n) + row(637231069485244909n), 3, /not after/);
  bad(head + row(637231069485244909n) + "637231069485244919, 0, nan, 0, 0, 0, 0, 1\n", 3, /y = "nan"/);
  bad(head + row(637231069485244909n) + row(637231069485244919n, 0.5), 3, /norm 0.5000/);
  bad(head + "2020-01-01, 0, 0, 0, 0, 0, 0, 1\n", 2, /\.NET ticks/);
  bad(head + row(637231069485244909n), 2, /at least 2 poses/);
});

test("the player interpolates at the trace's own timing and holds the last pose", () => {
  const head = "timestamp,x,y,z,qx,qy,qz,qw\n";
  const t = 637231069485244909n;
  const q = fromAxisAngle([0, 1, 0], (20 * Math.PI) / 180); // Unity quaternion; yaw flips sign into WebXR
  const csv = head + `${t}, 0, 0, 0, 0, 0, 0, 1\n` + `${t + 1000000n}, 1, 0, 2, ${q.join(", ")}\n`;
  const p = new TracePlayer(parseTrace(csv));
  assert.equal(p.durationMs, 100);
  const mid = p.sample(50);
  assert.deepEqual(mid.position, [0.5, 0, -1]);
  assert.ok(Math.abs(angleBetweenDeg(mid.orientation, [0, 0, 0, 1]) - 10) < 1e-9);
  assert.equal(mid.done, false);
  const end = p.sample(150);
  assert.equal(end.done, true);
  assert.deepEqual(end.position, [1, 0, -2]);
});
