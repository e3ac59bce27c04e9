"""The web client's depth-grid decode in Chromium: the synchronous fflate inflate (client_web/js/viewport.js
``decodeDepth``) against the asynchronous ``DecompressionStream`` it replaced, on real frames' grids.

The grids are the server's own: the demo figure rendered in stereo (two 32 x 32 grids per frame, zlib, base64, as
``frame.depth`` carries them) at a few playback times. In headless Chromium (Debian's binary) the page times, per
frame message, (1) the decode's wall time alone, and (2) inside a requestAnimationFrame loop whose main thread is
busy for ``--busy-ms`` each frame (a loaded page), how many animation frames pass between starting the decode and
having the grids: the frames that a client drawing by depth would draw by rotation meanwhile.

    python -m benchmarks.bench_depth_decode [--frames 300] [--busy-ms 8]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"

PAGE = """<!doctype html><meta charset="utf-8"><title>depth decode</title><script type="module">
import { decodeDepth } from "/js/viewport.js";

function fromBase64(b64) {
  const s = atob(b64);
  const out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out;
}
// the decode before fflate (client_web/js/viewport.js until this benchmark's commit)
async function inflateStream(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}
async function decodeStream(raw, eyes) {
  const grids = [];
  for (let i = 0; i < eyes; i++) {
    const bytes = await inflateStream(fromBase64(raw.eyes[i]));
    const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.length);
    const m = new Float64Array(raw.rows * raw.cols);
    for (let k = 0; k < m.length; k++) m[k] = view.getUint16(2 * k, true) / 1000;
    grids.push(m);
  }
  return { cols: raw.cols, rows: raw.rows, eyes: grids };
}
const busy = (ms) => { const end = performance.now() + ms; while (performance.now() < end); };
const frame = () => new Promise((r) => requestAnimationFrame(r));

window.bench = async (depths, busyMs) => {
  const out = {};
  for (const [name, run] of [["stream", (d) => decodeStream(d, 2)], ["fflate", (d) => decodeDepth(d, 2)]]) {
    for (const d of depths.slice(0, 20)) await run(d); // warm up
    const wall = [];
    for (const d of depths) {
      const t0 = performance.now();
      await run(d);
      wall.push(performance.now() - t0);
    }
    const t0 = performance.now();
    for (const d of depths) await run(d);
    const batchMs = (performance.now() - t0) / depths.length;
    const waited = [];
    for (const d of depths) {
      await frame();
      busy(busyMs);
      const r = run(d);
      let n = 0;
      if (r instanceof Promise) {
        let done = false;
        r.then(() => (done = true));
        await Promise.resolve(); // its chance to finish within this frame
        while (!done) { await frame(); busy(busyMs); n++; }
      }
      waited.push(n);
    }
    out[name] = { wall, batchMs, waited };
  }
  return out;
};
window.ready = true;
</script>"""


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (the base class's name)
        pass


def frame_depths(n: int) -> list[dict]:
    """``n`` frames' ``frame.depth`` of the demo figure in stereo (1280 x 720, the default head, along the loop)."""
    from predictor.pose import Pose
    from server.asset.default import default_asset_path
    from server.render.renderer import Renderer
    from server.render.view import View

    renderer = Renderer(default_asset_path())
    try:
        view = View.stereo(1280, 720)
        out = []
        for k in range(n):
            yaw = np.radians(10.0 * np.sin(k / 15.0))
            q = [0.0, float(np.sin(yaw / 2)), 0.0, float(np.cos(yaw / 2))]
            renderer.render(Pose(0.0, np.array([0.0, 1.6, 0.0]), np.array(q)), view, t_s=k / 30.0)
            out.append(renderer.depth_grids(32, 32).to_json())
        return out
    finally:
        renderer.close()


def _summary(values: list[float]) -> str:
    a = np.asarray(values, dtype=float)
    return f"median {np.median(a):8.3f}  p95 {np.percentile(a, 95):8.3f}  max {a.max():8.3f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frame messages decoded per method")
    parser.add_argument("--busy-ms", type=float, default=8.0, help="main-thread work per animation frame (ms)")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    depths = frame_depths(args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "bench.html").write_text(PAGE)
        os.symlink(REPO / "client_web" / "js", root / "js")
        os.symlink(REPO / "client_web" / "node_modules", root / "node_modules")
        server = ThreadingHTTPServer(("127.0.0.1", 0), partial(_QuietHandler, directory=str(root)))
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox"])
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{server.server_address[1]}/bench.html")
                page.wait_for_function("() => window.ready === true", timeout=30_000)
                result = page.evaluate("([d, b]) => window.bench(d, b)", [depths, args.busy_ms])
                version = browser.version
                browser.close()
        finally:
            server.shutdown()
    load = os.getloadavg()
    size = np.mean([sum(len(e) for e in d["eyes"]) for d in depths])
    print(f"Chromium {version}; load average {load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f}; {args.frames} frames")
    print(f"of the demo in stereo, two 32x32 grids each ({size:.0f} base64 characters a frame)")
    for name in ("stream", "fflate"):
        r = result[name]
        print(f"{name:7s} decode wall ms      {_summary(r['wall'])}; back to back {r['batchMs']:.3f} a frame")
        waited = np.asarray(r["waited"])
        print(
            f"{name:7s} animation frames waited (main thread busy {args.busy_ms:g} ms a frame): "
            f"{_summary(list(waited))}; decoded in the same frame {np.mean(waited == 0) * 100:.0f} %"
        )
    print(json.dumps({k: {"waited_mean": float(np.mean(v["waited"]))} for k, v in result.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
