// Unit tests of the page's geometry: conventions (docs/conventions.md), quaternions, reprojection, desktop control.
import assert from "node:assert/strict";
import { test } from "node:test";

import { unityToWebxr, webxrToUnity } from "../../../client_web/js/convention.js";
import { PoseHistory } from "../../../client_web/js/pose_history.js";
import {
  angleBetweenDeg, fromAxisAngle, multiply, normalize, rotate, slerp, toMat4,
} from "../../../client_web/js/quat.js";
import { identityMatrix, projectedCorners, reprojectionMatrix } from "../../../client_web/js/reprojection.js";
import { RollingWindow } from "../../../client_web/js/rolling.js";

const DEG = Math.PI / 180;
const close = (a, b, tol = 1e-9, msg = "") =>
  a.forEach((v, i) => assert.ok(Math.abs(v - b[i]) <= tol, `${msg} [${i}] ${v} vs ${b[i]} (${a} vs ${b})`));

test("WebXR -> Unity mirrors z and is its own inverse", () => {
  const u = webxrToUnity([0.1, 1.6, -0.3], [0.1, 0.2, 0.3, 0.927]);
  assert.deepEqual(u.position, [0.1, 1.6, 0.3]);
  assert.deepEqual(u.orientation, [-0.1, -0.2, 0.3, 0.927]);
  const back = unityToWebxr(u.position, u.orientation);
  assert.deepEqual(back.position, [0.1, 1.6, -0.3]);
  assert.deepEqual(back.orientation, [0.1, 0.2, 0.3, 0.927]);
});

test("the converted rotation is S R S: rotating a mirrored vector gives the mirrored rotated vector", () => {
  const S = (v) => [v[0], v[1], -v[2]];
  for (const [axis, ang] of [[[0, 1, 0], 30], [[1, 0, 0], -20], [normalize([1, 2, 3, 0]).slice(0, 3), 75]]) {
    const qx = fromAxisAngle(axis, ang * DEG);
    const qu = webxrToUnity([0, 0, 0], qx).orientation;
    for (const v of [[0, 0, -1], [1, 0, 0], [0.3, -0.5, 0.8]]) close(rotate(qu, S(v)), S(rotate(qx, v)), 1e-12);
  }
  // identity looks down -z in WebXR = +z in Unity (the viewing direction)
  close(S(rotate([0, 0, 0, 1], [0, 0, -1])), [0, 0, 1]);
});

test("quaternion helpers: product order, angle, slerp, matrix", () => {
  const a = fromAxisAngle([0, 1, 0], 90 * DEG);
  const b = fromAxisAngle([1, 0, 0], 90 * DEG);
  // a * b applies b first: x-rotation takes -z to +y; y-rotation keeps +y
  close(rotate(multiply(a, b), [0, 0, -1]), [0, 1, 0], 1e-12);
  assert.ok(Math.abs(angleBetweenDeg(a, [0, 0, 0, 1]) - 90) < 1e-9);
  assert.ok(angleBetweenDeg(a, a.map((x) => -x)) < 1e-6);
  close(slerp([0, 0, 0, 1], a, 0.5), fromAxisAngle([0, 1, 0], 45 * DEG), 1e-12);
  const m = toMat4(a); // column-major
  const v = [0.2, -0.4, 0.9];
  const mv = [0, 1, 2].map((r) => m[r] * v[0] + m[4 + r] * v[1] + m[8 + r] * v[2]);
  close(mv, rotate(a, v), 1e-12);
});

function perspective(fovyRad, aspect, near = 0.1, far = 100) {
  const f = 1 / Math.tan(fovyRad / 2);
  const p = new Float32Array(16);
  p[0] = f / aspect;
  p[5] = f;
  p[10] = (far + near) / (near - far);
  p[11] = -1;
  p[14] = (2 * far * near) / (near - far);
  return p;
}

test("reprojection is the identity when the head has not moved", () => {
  const P = perspective(90 * DEG, 1);
  const q = normalize([0.1, 0.3, -0.05, 0.9]);
  const corners = projectedCorners(reprojectionMatrix(P, q, P, q));
  close(corners.flat(), [-1, -1, 1, -1, -1, 1, 1, 1], 1e-5);
  close(projectedCorners(identityMatrix()).flat(), [-1, -1, 1, -1, -1, 1, 1, 1]);
});

test("turning the head left after rendering moves the picture right by the turn angle", () => {
  const P = perspective(90 * DEG, 1);
  const rendered = [0, 0, 0, 1];
  const current = fromAxisAngle([0, 1, 0], 10 * DEG); // +yaw about +y: the viewer turns left
  const m = reprojectionMatrix(P, rendered, P, current);
  // the rendered image centre (straight ahead then) is now 10 deg to the right: ndc x = tan(10)/tan(45)
  const c = [0, 0, 0, 0];
  for (let r = 0; r < 4; r++) c[r] = m[8 + r] + m[12 + r];
  assert.ok(Math.abs(c[0] / c[3] - Math.tan(10 * DEG)) < 1e-5, `centre at ${c[0] / c[3]}`);
  assert.ok(Math.abs(c[1] / c[3]) < 1e-6);
  const corners = projectedCorners(m);
  assert.ok(corners.every(([x], i) => x > [-1, 1, -1, 1][i]), "every corner moved right");
  // pitching up moves it down
  const up = projectedCorners(reprojectionMatrix(P, rendered, P, fromAxisAngle([1, 0, 0], 5 * DEG)));
  assert.ok(up.every(([, y], i) => y < [-1, -1, 1, 1][i]), "every corner moved down");
});

test("pose history interpolates and forgets old poses", () => {
  const h = new PoseHistory(1000);
  h.add(0, [0, 0, 0], [0, 0, 0, 1]);
  h.add(100, [1, 0, 0], fromAxisAngle([0, 1, 0], 20 * DEG));
  const mid = h.at(50);
  close(mid.position, [0.5, 0, 0]);
  assert.ok(Math.abs(angleBetweenDeg(mid.orientation, [0, 0, 0, 1]) - 10) < 1e-9);
  close(h.at(500).position, [1, 0, 0]); // later than the newest: the newest
  assert.equal(h.at(-1), null);
  for (let t = 200; t <= 3000; t += 100) h.add(t, [t, 0, 0], [0, 0, 0, 1]);
  assert.equal(h.at(1000), null);
  close(h.at(2550).position, [2550, 0, 0]);
});

test("rolling window medians and rates", () => {
  const w = new RollingWindow(1000);
  for (let t = 0; t < 1000; t += 100) w.push(t, t / 100);
  assert.equal(w.median(999), 4.5);
  assert.equal(w.ratePerS(999), 45);
  assert.equal(w.median(1550), 7.5); // only 600..900 left
  assert.equal(w.median(5000), null);
});
