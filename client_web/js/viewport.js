// The frame message's content viewport and depth grid (docs/protocol.md), checked against the eyes the
// page asked for and the decoded video frame: a box that cannot be placed is refused (an Error with one line),
// never drawn wrongly. headset/score/viewport.py makes the same checks for the fake headset.
// Pixels: integers, origin at the top-left, x right, y down.

export const DEPTH_FORMAT = "zlib-u16le-mm";
/** The largest depth grid accepted along either axis (cells). */
export const MAX_DEPTH_CELLS = 256;

function isInt(v) {
  return typeof v === "number" && Number.isInteger(v);
}

function rect(raw, what) {
  if (!Array.isArray(raw) || raw.length !== 4) throw new Error(`${what} ${JSON.stringify(raw)} is not [x, y, w, h]`);
  if (!raw.every(isInt)) throw new Error(`${what} ${JSON.stringify(raw)} is not four whole pixels`);
  const [x, y, w, h] = raw;
  if (x < 0 || y < 0 || w < 1 || h < 1) throw new Error(`${what} ${JSON.stringify(raw)}: x, y must be >= 0 and w, h >= 1`);
  return raw.slice();
}

/**
 * `frame.viewport` -> Map(eye -> {box: [x, y, w, h], video: [x, y, w, h]}) (an eye absent: nothing to draw), or
 * null when the frame has none (whole eyes). Throws on a box that is malformed, outside its eye, a video rect
 * outside the decoded frame, or sizes that do not keep one density (up to a pixel of rounding).
 */
export function parseViewport(raw, eyes, eyeW, eyeH, videoW, videoH) {
  if (raw === undefined || raw === null) return null;
  if (!Array.isArray(raw)) throw new Error(`viewport ${JSON.stringify(raw)} is not a list`);
  const out = new Map();
  raw.forEach((entry, i) => {
    const where = `viewport[${i}]`;
    if (!entry || typeof entry !== "object" || Array.isArray(entry)) throw new Error(`${where} is not an object`);
    const eye = entry.eye;
    if (!isInt(eye) || eye < 0 || eye >= eyes) throw new Error(`${where}.eye ${eye} is not an eye of this ${eyes}-eye stream`);
    if (out.has(eye)) throw new Error(`${where}: eye ${eye} placed twice`);
    const box = rect(entry.box, `${where}.box`);
    const video = rect(entry.video, `${where}.video`);
    if (box[0] + box[2] > eyeW || box[1] + box[3] > eyeH) {
      throw new Error(`${where}.box [${box}] is outside the ${eyeW}x${eyeH} eye`);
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

async function inflate(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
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
 * or null when absent. Rejects a grid of the wrong size, another format or bytes that do not decode.
 */
export async function decodeDepth(raw, eyes) {
  if (raw === undefined || raw === null) return null;
  checkDepthShape(raw, eyes);
  const grids = [];
  for (let i = 0; i < eyes; i++) {
    let bytes;
    try {
      bytes = await inflate(fromBase64(raw.eyes[i]));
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
