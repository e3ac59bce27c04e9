// Helper for tests/browser/test_quat_js.py: run the page's quaternion helpers (client_web/js/quat.js) and its
// WebXR <-> Unity mirror (convention.js) on the inputs in a JSON file, print every result as JSON.
// usage: node quat_tool.mjs INPUT.json  (INPUT: {"a": [[x, y, z, w], ...], "b": [...], "v": [[x, y, z], ...],
//        "u": [...], "raw": [[x, y, z, w], ...], "axis": [[x, y, z], ...], "angle": [...]}; quaternions scalar last)
import { readFileSync } from "node:fs";

import { webxrToUnity } from "../../../client_web/js/convention.js";
import {
  angleBetweenDeg, conjugate, distance3, fromAxisAngle, lerp3, multiply, normalize, rotate, slerp, toMat4,
} from "../../../client_web/js/quat.js";

const input = JSON.parse(readFileSync(process.argv[2], "utf8"));
const { a, b, v, u, raw, axis, angle } = input;
const each = (f) => a.map((_, i) => f(i));
const out = {
  normalize: raw.map((q) => normalize(q)),
  conjugate: a.map((q) => conjugate(q)),
  multiply: each((i) => multiply(a[i], b[i])),
  rotate: each((i) => rotate(a[i], v[i])),
  angleBetweenDeg: each((i) => angleBetweenDeg(a[i], b[i])),
  slerp: each((i) => slerp(a[i], b[i], u[i])),
  fromAxisAngle: axis.map((ax, i) => fromAxisAngle(ax, angle[i])),
  toMat4: a.map((q) => toMat4(q)),
  lerp3: each((i) => lerp3(v[i], v[(i + 1) % v.length], u[i])),
  distance3: each((i) => distance3(v[i], v[(i + 1) % v.length])),
  webxrToUnity: a.map((q) => webxrToUnity([0, 0, 0], q).orientation),
  normalizeZero: (() => {
    try {
      normalize([0, 0, 0, 0]);
      return "no error";
    } catch (e) {
      return String(e.message);
    }
  })(),
};
process.stdout.write(JSON.stringify(out));
