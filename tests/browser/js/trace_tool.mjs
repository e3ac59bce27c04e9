// Helper for tests/browser/test_client_units.py: the page's trace code on files.
//   node trace_tool.mjs parse FILE        -> JSON [{tMs, position, orientation}] (WebXR frame)
//   node trace_tool.mjs record IN.json    -> CSV on stdout, from [[unixMs, [x,y,z], [qx,qy,qz,qw]], ...] (WebXR)
import { readFileSync } from "node:fs";

import { parseTrace, TraceRecorder } from "../../../client_web/js/trace.js";

const [cmd, file] = process.argv.slice(2);
if (cmd === "parse") {
  try {
    process.stdout.write(JSON.stringify(parseTrace(readFileSync(file, "utf8"), file)));
  } catch (e) {
    process.stderr.write(`${e.name}: ${e.message}\n`);
    process.exit(2);
  }
} else if (cmd === "record") {
  const rec = new TraceRecorder();
  for (const [t, p, q] of JSON.parse(readFileSync(file, "utf8"))) rec.add(t, p, q);
  process.stdout.write(rec.toCSV());
} else {
  process.stderr.write(`unknown command ${cmd}\n`);
  process.exit(2);
}
