// Unit tests of the XR session's choices (client_web/js/xr_session.js): which display rate it asks for (issue 15).
import assert from "node:assert/strict";
import { test } from "node:test";

import { pickFrameRate } from "../../../client_web/js/xr_session.js";

test("the rate asked for in the URL, when the display offers it", () => {
  assert.equal(pickFrameRate(new Float32Array([72, 80, 90, 120]), 80), 80);
  assert.equal(pickFrameRate([60], 60), 60);
});

test("else the display's highest rate up to 120 Hz", () => {
  assert.equal(pickFrameRate(new Float32Array([72, 80, 90, 120, 144]), null), 120);
  assert.equal(pickFrameRate([72, 90], 75), 90); // 75 is not offered
  assert.equal(pickFrameRate([60], null), 60); // HoloLens 2
});

test("above 120 Hz only when nothing else is offered", () => {
  assert.equal(pickFrameRate([144, 240], null), 240);
});

test("nothing to choose from: no rate (the session keeps its own)", () => {
  assert.equal(pickFrameRate(undefined, 72), null);
  assert.equal(pickFrameRate([], null), null);
  assert.equal(pickFrameRate([NaN, -1, 0], null), null);
});
