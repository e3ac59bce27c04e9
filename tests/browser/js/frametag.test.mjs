// Unit tests of the page's frame-tag decoder (client_web/js/frametag.js) against docs/frametag.md.
import assert from "node:assert/strict";
import { test } from "node:test";

import { blockSidePx, crc8, decodeTag, stampTag, stripSizePx, tagBits } from "../../../client_web/js/frametag.js";

test("block side follows the spec, rounding half up", () => {
  assert.equal(blockSidePx(480), 8);
  assert.equal(blockSidePx(720), 12);
  assert.equal(blockSidePx(1080), 18);
  assert.equal(blockSidePx(300), 8); // 2 * 3 = 6, below the minimum
  assert.equal(blockSidePx(1260), 22); // 10.5 rounds up to 11 (banker's rounding would give 20)
  assert.deepEqual(stripSizePx(720), { width: 384, height: 12 });
});

test("CRC-8/SMBUS check value and the worked examples", () => {
  assert.equal(crc8([..."123456789"].map((c) => c.charCodeAt(0))), 0xf4);
  const bits = (n) => tagBits(n).join("");
  assert.equal(bits(1), "00000000000000000000000100000111");
  assert.equal(bits(1000), "00000000000000111110100010101001");
  assert.equal(bits(0x123456), "00010010001101000101011001111100");
});

function frame(w, h, fill = 90) {
  const px = new Uint8ClampedArray(w * h * 4);
  for (let i = 0; i < px.length; i += 4) {
    px[i] = fill;
    px[i + 1] = fill + 20;
    px[i + 2] = fill + 40;
    px[i + 3] = 255;
  }
  return px;
}

test("stamped frames decode to their number at 480p and 720p, also with coding noise", () => {
  let seed = 7;
  const rand = () => ((seed = (seed * 1103515245 + 12345) % 2 ** 31) / 2 ** 31) * 2 - 1;
  for (const [w, h] of [[640, 480], [1280, 720], [852, 480]]) {
    for (const n of [1, 2, 255, 1000, 65535, 0x123456, 2 ** 24 - 1]) {
      const px = frame(w, h);
      stampTag(px, w, h, n);
      assert.equal(decodeTag(px, w, h, h), n, `${w}x${h} n=${n}`);
      for (let i = 0; i < px.length; i += 4) {
        for (let c = 0; c < 3; c++) px[i + c] = px[i + c] + rand() * 60; // +-60 on every pixel
      }
      assert.equal(decodeTag(px, w, h, h), n, `${w}x${h} n=${n} with noise`);
    }
  }
});

test("the frame number wraps at 2^24", () => {
  const px = frame(640, 480);
  stampTag(px, 640, 480, 2 ** 24 + 5);
  assert.equal(decodeTag(px, 640, 480, 480), 5);
});

test("no tag: a corrupted bit, a plain frame, a frame too small", () => {
  const px = frame(640, 480);
  stampTag(px, 640, 480, 4242);
  // flip block 5's centre to white/black: the CRC no longer matches
  for (let y = 2; y < 6; y++) for (let x = 5 * 8; x < 6 * 8; x++) for (let c = 0; c < 3; c++) px[(y * 640 + x) * 4 + c] ^= 255;
  assert.equal(decodeTag(px, 640, 480, 480), null);
  const grey = frame(640, 480, 200); // all white-ish: bits all 1, CRC of 0xFFFFFF is not 0xFF
  assert.equal(decodeTag(grey, 640, 480, 480), null);
  assert.equal(decodeTag(frame(200, 480), 200, 480, 480), null); // narrower than 32*b
});

test("a buffer of only the strip's rows decodes (what the page reads from its small canvas)", () => {
  const full = frame(1280, 720);
  stampTag(full, 1280, 720, 812);
  const { width, height } = stripSizePx(720);
  const strip = new Uint8ClampedArray(width * height * 4);
  for (let y = 0; y < height; y++) strip.set(full.subarray(y * 1280 * 4, y * 1280 * 4 + width * 4), y * width * 4);
  assert.equal(decodeTag(strip, width, height, 720, 1280), 812);
});
