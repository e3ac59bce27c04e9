// The frame message's content viewport and depth grid (docs/protocol.md), checked against the eyes the
// page asked for and the decoded video frame: a box that cannot be placed is refused (an Error with one line),
// never drawn wrongly. headset/score/viewport.py makes the same checks for the fake headset.
// Pixels: integers, origin at the top-left, x right, y down.
// Depth grids are inflated synchronously with fflate, so that a frame's grid is ready in the XR frame that first
// draws it (the browser's DecompressionStream is asynchronous: on a loaded page its promise could resolve after the
// frame had been replaced, and the frame was drawn by rotation meanwhile).

import { unzlibSync } from "../node_modules/fflate/esm/browser.js";

export const DEPTH_FORMAT = "zlib-u16le-mm";
/** The largest depth grid accepted along either axis (cells). */
export const MAX_DEPTH_CELLS = 256;

function isInt(v) {
  return typeof v === "number" && Number.isInteger(v);
}

/** How far a box may reach past each edge of its eye, as a share of the eye's width and height (the margin
 * rendered beyond the edge, which reprojection brings into view when the head turns; server/protocol/viewport.py). */
export const MAX_OVERSCAN = 0.25;

/** The most pixels a box may reach past either edge of an eye `eyePx` pixels wide (or high). */
export function overscanPx(eyePx) {
  return Math.floor(MAX_OVERSCAN * eyePx);
}

function rect(raw, what, signed = false) {
  if (!Array.isArray(raw) || raw.length !== 4) throw new Error(`${what} ${JSON.stringify(raw)} is not [x, y, w, h]`);
  if (!raw.every(isInt)) throw new Error(`${what} ${JSON.stringify(raw)} is not four whole pixels`);
  const [x, y, w, h] = raw;
  if (signed && (w < 1 || h < 1)) throw new Error(`${what} ${JSON.stringify(raw)} must have w, h >= 1`);
  if (!signed && (x < 0 || y < 0 || w < 1 || h < 1)) {
    throw new Error(`${what} ${JSON.stringify(raw)}: x, y must be >= 0 and w, h >= 1`);
  }
  return raw.slice();
}

/**
 * `frame.viewport` -> Map(eye -> {box: [x, y, w, h], video: [x, y, w, h]}) (an eye absent: nothing to draw), or
 * null when the frame has none (whole eyes). Throws on a box that is malformed, outside its eye grown by
 * MAX_OVERSCAN of its size past each edge, a video rect
 * outside the decoded frame, or sizes that do not keep one density (up to a pixel of rounding); and on boxes with
 * a `foveation` layout (the frame's `frame.foveation`): content boxes are never packed.
 */
export function parseViewport(raw, eyes, eyeW, eyeH, videoW, videoH, foveation = null) {
  if (raw === undefined || raw === null) return null;
  if (!Array.isArray(raw)) throw new Error(`viewport ${JSON.stringify(raw)} is not a list`);
  if (foveation !== undefined && foveation !== null) {
    throw new Error("frame.viewport comes with frame.foveation: content boxes are never packed");
  }
  const out = new Map();
  raw.forEach((entry, i) => {
    const where = `viewport[${i}]`;
    if (!entry || typeof entry !== "object" || Array.isArray(entry)) throw new Error(`${where} is not an object`);
    const eye = entry.eye;
    if (!isInt(eye) || eye < 0 || eye >= eyes) throw new Error(`${where}.eye ${eye} is not an eye of this ${eyes}-eye stream`);
    if (out.has(eye)) throw new Error(`${where}: eye ${eye} placed twice`);
    const box = rect(entry.box, `${where}.box`, true);
    const video = rect(entry.video, `${where}.video`);
    const ox = overscanPx(eyeW);
    const oy = overscanPx(eyeH);
    if (box[0] < -ox || box[1] < -oy || box[0] + box[2] > eyeW + ox || box[1] + box[3] > eyeH + oy) {
      throw new Error(`${where}.box [${box}] is outside the ${eyeW}x${eyeH} eye (+${ox}/${oy} px overscan)`);
    }
    if (video[0] + video[2] > videoW || video[1] + video[3] > videoH) {
      throw new Error(`${where}.video [${video}] is outside the ${videoW}x${videoH} video frame`);
    }
    if (Math.abs(video[2] * box[3] - video[3] * box[2]) > Math.max(box[2], box[3])) {
      throw new Error(`${where}: video ${video[2]}x${video[3]} is not the box ${box[2]}x${box[3]} at one density`);
    }
    out.set(eye, { box, video });
  });
  return out;
}

function fromBase64(b64) {
  const s = atob(b64);
  const out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out;
}

/** The zlib stream's Adler-32 (RFC 1950), which fflate does not check: a corrupted grid is refused as Python's
 * zlib refuses it. */
function adler32(bytes) {
  let a = 1;
  let b = 0;
  for (let i = 0; i < bytes.length; i += 3800) { // sums stay below 2^53 between the reductions
    const end = Math.min(bytes.length, i + 3800);
    for (let k = i; k < end; k++) {
      a += bytes[k];
      b += a;
    }
    a %= 65521;
    b %= 65521;
  }
  return ((b << 16) | a) >>> 0;
}

function inflate(zlib) {
  const n = zlib.length;
  if (n < 6) throw new Error("too short for zlib");
  const bytes = unzlibSync(zlib);
  const stored = ((zlib[n - 4] << 24) | (zlib[n - 3] << 16) | (zlib[n - 2] << 8) | zlib[n - 1]) >>> 0;
  if (stored !== adler32(bytes)) throw new Error("bad checksum");
  return bytes;
}

/** Throws (one line) unless `frame.depth` is a grid this client reads: the format, sizes and one grid per eye (the
 * decompressed length is checked by decodeDepth). */
export function checkDepthShape(raw, eyes) {
  if (typeof raw !== "object" || raw === null) throw new Error("depth is not an object");
  if (raw.format !== DEPTH_FORMAT) throw new Error(`depth.format ${JSON.stringify(raw.format)} is not "${DEPTH_FORMAT}"`);
  for (const name of ["cols", "rows"]) {
    const n = raw[name];
    if (!isInt(n) || n < 1 || n > MAX_DEPTH_CELLS) throw new Error(`depth.${name} ${n} is not a whole number in 1..${MAX_DEPTH_CELLS}`);
  }
  if (!Array.isArray(raw.eyes) || raw.eyes.length !== eyes) {
    throw new Error(`depth.eyes must list one grid for each of the ${eyes} eyes`);
  }
}

/**
 * `frame.depth` -> {cols, rows, eyes: [Float64Array(rows * cols) in metres, row 0 at the top, 0 = no surface]},
 * or null when absent; synchronous (zlib, RFC 1950, inflated by fflate). Throws (one line) on a grid of the wrong
 * size or eye count, another format or bytes that do not decode.
 */
export function decodeDepth(raw, eyes) {
  if (raw === undefined || raw === null) return null;
  checkDepthShape(raw, eyes);
  const grids = [];
  for (let i = 0; i < eyes; i++) {
    let bytes;
    try {
      bytes = inflate(fromBase64(raw.eyes[i]));
    } catch {
      throw new Error(`depth.eyes[${i}] is not base64 of zlib data`);
    }
    if (bytes.length !== 2 * raw.rows * raw.cols) {
      throw new Error(`depth.eyes[${i}] holds ${bytes.length} bytes, not ${raw.rows}x${raw.cols} uint16`);
    }
    const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.length);
    const m = new Float64Array(raw.rows * raw.cols);
    for (let k = 0; k < m.length; k++) m[k] = view.getUint16(2 * k, true) / 1000;
    grids.push(m);
  }
  return { cols: raw.cols, rows: raw.rows, eyes: grids };
}
