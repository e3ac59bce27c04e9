// In-band frame tag decoder (spec: docs/frametag.md, v1). Pure functions, no DOM: the same code runs in the page
// and under node's test runner. The Python reference is server/protocol/frametag.py (stamp/decode).

export const N_BLOCKS = 32;
const NUMBER_BITS = 24;

/** Block side b in px for a frame `heightPx` high: max(8, 2 * floor(H / 120 + 0.5)) (round half up). */
export function blockSidePx(heightPx) {
  return Math.max(8, 2 * Math.floor(heightPx / 120 + 0.5));
}

/** CRC-8/SMBUS of an iterable of bytes: polynomial 0x07, init 0, no reflection, no final xor. */
export function crc8(bytes) {
  let crc = 0;
  for (const byte of bytes) {
    crc ^= byte & 0xff;
    for (let i = 0; i < 8; i++) {
      crc = crc & 0x80 ? ((crc << 1) ^ 0x07) & 0xff : (crc << 1) & 0xff;
    }
  }
  return crc;
}

/** The 3 big-endian bytes of `n` mod 2^24. */
function numberBytes(n) {
  return [(n >>> 16) & 0xff, (n >>> 8) & 0xff, n & 0xff];
}

/** The 32 tag bits for `number` (block 0 first), as an array of 0/1. */
export function tagBits(number) {
  const n = ((number % (1 << NUMBER_BITS)) + (1 << NUMBER_BITS)) % (1 << NUMBER_BITS);
  const word = n * 256 + crc8(numberBytes(n));
  const bits = [];
  for (let i = N_BLOCKS - 1; i >= 0; i--) bits.push(Math.floor(word / 2 ** i) % 2);
  return bits;
}

/** The size of the strip (the region a decoder must read) for a frame `heightPx` high: {width, height} in px. */
export function stripSizePx(heightPx) {
  const b = blockSidePx(heightPx);
  return { width: N_BLOCKS * b, height: b };
}

/**
 * Decode the tag from RGBA pixels.
 * @param {Uint8ClampedArray|Uint8Array} rgba  pixels, row 0 at the top, 4 bytes per pixel
 * @param {number} widthPx   width of the pixel buffer (its row length in pixels)
 * @param {number} rowsPx    rows in the buffer (may be only the strip's rows)
 * @param {number} frameHeightPx  height of the whole video frame (sets the block side)
 * @param {number} frameWidthPx   width of the whole video frame (a frame narrower than 32*b has no tag)
 * @returns {number|null} the frame number, or null when there is no valid tag
 */
export function decodeTag(rgba, widthPx, rowsPx, frameHeightPx, frameWidthPx = widthPx) {
  const b = blockSidePx(frameHeightPx);
  if (frameWidthPx < N_BLOCKS * b || frameHeightPx < b) return null;
  if (widthPx < N_BLOCKS * b || rowsPx < b) return null;
  const lo = Math.floor(b / 4);
  const size = Math.floor(b / 2);
  let word = 0;
  const bits = [];
  for (let i = 0; i < N_BLOCKS; i++) {
    let sum = 0;
    for (let y = lo; y < lo + size; y++) {
      for (let x = i * b + lo; x < i * b + lo + size; x++) {
        const o = (y * widthPx + x) * 4;
        sum += 0.299 * rgba[o] + 0.587 * rgba[o + 1] + 0.114 * rgba[o + 2];
      }
    }
    bits.push(sum / (size * size) >= 128 ? 1 : 0);
  }
  for (const bit of bits) word = word * 2 + bit;
  const n = Math.floor(word / 256);
  const crc = word % 256;
  return crc8(numberBytes(n)) === crc ? n : null;
}

/** Paint the tag for `number` into RGBA pixels (for tests and the self-check page; the server stamps real frames). */
export function stampTag(rgba, widthPx, frameHeightPx, number) {
  const b = blockSidePx(frameHeightPx);
  const bits = tagBits(number);
  for (let y = 0; y < b; y++) {
    for (let x = 0; x < N_BLOCKS * b; x++) {
      const v = bits[Math.floor(x / b)] ? 255 : 0;
      const o = (y * widthPx + x) * 4;
      rgba[o] = v;
      rgba[o + 1] = v;
      rgba[o + 2] = v;
      rgba[o + 3] = 255;
    }
  }
}
