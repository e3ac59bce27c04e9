// Helper for tests/browser/test_viewport_js.py: run the page's content-viewport checks (client_web/js/viewport.js)
// and depth mesh (depth_mesh.js) on the cases in a JSON file, print every result as JSON.
// usage: node viewport_tool.mjs INPUT.json  (INPUT: {"viewports": [{raw, eyes, eye: [w, h], video: [w, h]}, ...],
//        "depths": [{raw, eyes}, ...], "meshes": [{box, eye: [w, h], depth: {rows, cols, grid}, projRendered,
//        rendered, projDisplay, display}, ...], "fills": [{grid, rows, cols}, ...]}; matrices column-major)
import { readFileSync } from "node:fs";

import { filledDepth, meshVertices } from "../../../client_web/js/depth_mesh.js";
import { decodeDepth, parseViewport } from "../../../client_web/js/viewport.js";

const input = JSON.parse(readFileSync(process.argv[2], "utf8"));
const attempt = (f) => {
  try {
    return { ok: f() };
  } catch (e) {
    return { error: e.message };
  }
};
const viewports = input.viewports.map((c) =>
  attempt(() => {
    const m = parseViewport(c.raw, c.eyes, c.eye[0], c.eye[1], c.video[0], c.video[1], c.foveation ?? null);
    return m === null ? null : Object.fromEntries(m);
  }),
);
const depths = [];
for (const c of input.depths) {
  try {
    const d = decodeDepth(c.raw, c.eyes);
    if (d instanceof Promise) throw new Error("decodeDepth returned a promise: it must decode synchronously");
    depths.push({ ok: d === null ? null : { rows: d.rows, cols: d.cols, eyes: d.eyes.map((g) => Array.from(g)) } });
  } catch (e) {
    depths.push({ error: e.message });
  }
}
const meshes = input.meshes.map((c) => {
  const m = meshVertices(c.box, c.eye[0], c.eye[1], c.depth, c.projRendered, c.rendered, c.projDisplay, c.display);
  return { clip: Array.from(m.clip), quad: Array.from(m.quad), indices: Array.from(m.indices) };
});
const fills = input.fills.map((c) => Array.from(filledDepth(c.grid, c.rows, c.cols)));
console.log(JSON.stringify({ viewports, depths, meshes, fills }));
