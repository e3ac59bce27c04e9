"""The seen-picture score's cost per eye (docs/replay.md, "Seen-picture score").

    .venv/bin/python -m benchmarks.bench_score [--repeat 3] [--only "HoloLens 2"]

For HoloLens-2-class and Quest-3-class eyes, a stereo foveated frame of the demo is rendered by the server's own
Renderer at a quarter of the eye's size per axis (as the quality controller streams it on a CPU box) for a pose 2 deg
of yaw off the true one; then, per eye, each step of scoring it is timed as ``vvcast score`` runs it in one process:
the reference render at the true pose at full size (server.render), the reconstruction with rotation reprojection
(headset.score.reconstruct), FLIP (flip-evaluator, at the full size), and the cheap metrics (PSNR-Y, holes,
registration; headset.score.metrics). Medians over ``--repeat`` runs in ms, and the samples a minute one process
scores with every metric (a sample is both eyes); the machine's load is printed (a shared box makes every number
larger).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

#: (name, eye width, eye height)
HEADSETS = (("HoloLens 2", 1440, 936), ("Quest 3", 2064, 2208))
STREAM_SCALE = 0.25
YAW_ERROR_DEG = 2.0


def _median_ms(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """The median time of ``repeat`` calls after one untimed call (imports, caches), and the last result."""
    fn()
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return float(np.median(times)), out


def _yaw(deg: float) -> np.ndarray:
    half = math.radians(deg) / 2.0
    return np.array([0.0, math.sin(half), 0.0, math.cos(half)])


def bench_eye_size(name: str, eye_w: int, eye_h: int, repeat: int) -> dict[str, Any]:
    from headset.score import metrics
    from headset.score.reconstruct import EyeView as ShownView
    from headset.score.reconstruct import reconstruct_eye
    from headset.score.reference import EyeSpec, ReferenceRenderer
    from predictor.pose import Pose
    from server.asset.default import default_asset_path
    from server.protocol.constants import DEFAULT_HEAD_POSITION_M
    from server.protocol.foveation import FoveationLayout, FoveationSettings
    from server.render.renderer import Renderer
    from server.render.view import View

    asset = default_asset_path()
    position = np.array(DEFAULT_HEAD_POSITION_M)
    rendered, true = _yaw(YAW_ERROR_DEG), _yaw(0.0)
    sw, sh = 2 * round(eye_w * STREAM_SCALE / 2), 2 * round(eye_h * STREAM_SCALE / 2)
    stream_view = View.stereo(2 * sw, sh, vfov_deg=60.0)
    layout = FoveationLayout.for_frame(2 * sw, sh, 2, FoveationSettings())
    with Renderer(asset, tag=True) as renderer:
        picture = renderer.render(
            Pose(0.0, position, rendered), stream_view, t_s=0.5 / 30, frame_number=7, foveation=layout
        )
    full = View.stereo(2 * eye_w, eye_h, vfov_deg=60.0)
    eye = full.eyes[0]
    spec = EyeSpec(eye_w, eye_h, eye.projection, tuple(eye.eye_offset_m))
    view = ShownView(eye_w, eye_h, eye.projection, tuple(rendered), tuple(true))
    with ReferenceRenderer(asset) as reference:
        ref_ms, ref = _median_ms(lambda: reference.render_eye(0, position, true, spec), repeat)
    rec_ms, shown = _median_ms(lambda: reconstruct_eye(picture, 0, 2, layout, view, "rotation", None), repeat)
    ref_f = ref.astype(np.float32) / 255.0
    valid = np.asarray(shown.valid, dtype=bool)
    ppd = metrics.pixels_per_degree(eye.projection, eye_h)
    flip_ms, error = _median_ms(lambda: metrics.flip_map(ref_f, shown.rgb, valid, ppd), repeat)
    cheap_ms, cheap = _median_ms(lambda: metrics.score_eye(ref_f, shown.rgb, valid, ppd=None), repeat)
    per_eye_ms = ref_ms + rec_ms + flip_ms + cheap_ms
    return {
        "name": name,
        "eye": f"{eye_w}x{eye_h}",
        "stream": f"{2 * sw}x{sh}"
        + ("" if layout is None else f" packed {layout.packed_size[0]}x{layout.packed_size[1]}"),
        "reference_ms": ref_ms,
        "reconstruct_ms": rec_ms,
        "flip_ms": flip_ms,
        "cheap_ms": cheap_ms,
        "per_eye_ms": per_eye_ms,
        "samples_per_min": 60_000.0 / (2 * per_eye_ms),
        "flip_mean": metrics.flip_mean(error, valid),
        "reg_px": cheap[0].reg_px,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per step (median; default 3)")
    parser.add_argument("--only", default=None, help="one headset class by name")
    args = parser.parse_args(argv)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} cores")
    print(
        f"{'class':<11} {'eye':>9} {'stream':>26} {'reference':>9} {'reconstr.':>9} {'FLIP':>8} {'cheap':>7} "
        f"{'per eye':>8} {'samples/min':>11} {'FLIP mean':>9} {'reg px':>6}"
    )
    for name, w, h in HEADSETS:
        if args.only and args.only != name:
            continue
        r = bench_eye_size(name, w, h, args.repeat)
        print(
            f"{r['name']:<11} {r['eye']:>9} {r['stream']:>26} {r['reference_ms']:>9.0f} {r['reconstruct_ms']:>9.0f} "
            f"{r['flip_ms']:>8.0f} {r['cheap_ms']:>7.0f} {r['per_eye_ms']:>8.0f} {r['samples_per_min']:>11.1f} "
            f"{r['flip_mean']:>9.4f} {r['reg_px']:>6.1f}"
        )
    print("ms per eye, medians; one process (vvcast score runs min(2, cores) of them)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
