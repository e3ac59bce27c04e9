// Helper for tests/browser/test_client_units.py: decode the tags of raw RGBA frames with the page's decoder.
// usage: node decode_frames.mjs FILE WIDTH HEIGHT COUNT  -> JSON list of numbers (null: no tag)
import { readFileSync } from "node:fs";

import { decodeTag } from "../../../client_web/js/frametag.js";

const [file, w, h, count] = process.argv.slice(2);
const W = Number(w);
const H = Number(h);
const buf = readFileSync(file);
const out = [];
for (let i = 0; i < Number(count); i++) {
  const px = new Uint8Array(buf.buffer, buf.byteOffset + i * W * H * 4, W * H * 4);
  out.push(decodeTag(px, W, H, H));
}
process.stdout.write(JSON.stringify(out));
