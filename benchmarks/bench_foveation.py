"""Foveated encoding benchmark: what packing saves and what the centre keeps.

    .venv/bin/python -m benchmarks.bench_foveation [--frames 40] [--trace ../shared/traces/hololens/1.csv]

For headset-class stereo frames, the demo asset is rendered along a real head-motion recording (30 frames a
second of it) twice per pose, whole and foveated (the server's own Renderer and GL packing pass, default layout:
centre half of each axis at full density, periphery at half), and each stream is encoded as aiortc does (libx264,
Baseline, tune zerolatency, yuv420p) at the same fixed bitrate, then decoded; the foveated one is unpacked as the
client's shader does (server/protocol/foveation.unpack). Columns: pixels the encoder gets, render (+ pack) and
encode medians in ms, the bitrate it actually used, and the PSNR (dB) of each eye's full-density centre and of the
whole eye, both against the unfoveated render before encoding. A second pass at constant quality (CRF 23) gives
the bitrate each needs for the same quality setting ("kbit/s @crf"). Medians; the machine's load is printed.
"""

from __future__ import annotations

import argparse
import fractions
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import av
import numpy as np

REPO = Path(__file__).resolve().parent.parent
DEFAULT_TRACE = REPO.parent / "shared" / "traces" / "hololens" / "1.csv"
FPS = 30

#: (name, eye width, eye height)
HEADSETS = (("HoloLens 2", 1440, 936), ("Quest 3 x0.5", 1032, 1104), ("Quest 3", 2064, 2208))


@dataclass
class Stream:
    """One encoded stream and what was measured of it."""

    width: int
    height: int
    bitrate_kbps: int | None
    crf: int | None = None
    encode_ms: list[float] = field(default_factory=list)
    bytes: int = 0
    frames: int = 0

    def __post_init__(self) -> None:
        c = av.CodecContext.create("libx264", "w")
        c.width, c.height, c.pix_fmt = self.width, self.height, "yuv420p"
        c.framerate = fractions.Fraction(FPS, 1)
        c.time_base = fractions.Fraction(1, FPS)
        options = {"level": "31", "tune": "zerolatency"}
        if self.crf is not None:
            options["crf"] = str(self.crf)
        else:
            c.bit_rate = int(self.bitrate_kbps * 1000)
        c.options = options
        c.profile = "Baseline"
        self.encoder = c
        self.decoder = av.CodecContext.create("h264", "r")

    def push(self, rgb: np.ndarray, index: int) -> np.ndarray | None:
        """Encode one RGB frame; the decoded RGB frame when the decoder gives one back."""
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24").reformat(format="yuv420p")
        frame.pts = index
        t0 = time.perf_counter()
        packets = self.encoder.encode(frame)
        self.encode_ms.append((time.perf_counter() - t0) * 1000)
        out = None
        for packet in packets:
            self.bytes += packet.size
            for decoded in self.decoder.decode(packet):
                out = decoded.to_ndarray(format="rgb24")
        self.frames += 1
        return out

    @property
    def kbps(self) -> float:
        return self.bytes * 8 / 1000 / (self.frames / FPS)


class Psnr:
    """Accumulated squared error -> PSNR (dB)."""

    def __init__(self) -> None:
        self.sq, self.n = 0.0, 0

    def add(self, a: np.ndarray, b: np.ndarray) -> None:
        d = a.astype(np.float64) - b
        self.sq += float((d * d).sum())
        self.n += d.size

    @property
    def db(self) -> float:
        return float("inf") if not self.sq else 10 * np.log10(255.0**2 * self.n / self.sq)


def _poses(trace_path: Path, frames: int):
    from predictor.pose import Pose
    from predictor.traces.loader import load_trace
    from predictor.traces.sampling import interpolate
    from server import protocol as p

    trace = load_trace(trace_path)
    t = trace.t_s[0] + 1.0 + np.arange(frames) / FPS
    pos, quat = interpolate(trace, t)
    origin = np.asarray(p.DEFAULT_HEAD_POSITION_M)
    return [Pose(float(ti), pi + origin, qi) for ti, pi, qi in zip(t, pos, quat, strict=True)]


def run_size(renderer, name: str, eye_w: int, eye_h: int, poses, bitrate_kbps: int) -> list[dict]:
    from server.protocol import foveation
    from server.protocol.foveation import FoveationLayout, FoveationSettings
    from server.render.view import View

    view = View.stereo(2 * eye_w, eye_h, vfov_deg=90.0)
    layout = FoveationLayout.for_frame(view.width, view.height, 2, FoveationSettings())
    assert layout is not None
    pw, ph = layout.packed_size
    modes = {
        "whole": (None, (view.width, view.height)),
        "foveated": (layout, (pw, ph)),
    }
    rows = []
    rows_c, cols_c = foveation.centre_box(layout)
    for mode, (lay, (w, h)) in modes.items():
        fixed, crf = Stream(w, h, bitrate_kbps), Stream(w, h, None, crf=23)
        render_ms: list[float] = []
        centre, whole = Psnr(), Psnr()
        pending: list[np.ndarray] = []
        for i, pose in enumerate(poses):
            source = renderer.render(pose, view, t_s=i / FPS)
            t0 = time.perf_counter()
            frame = renderer.render(pose, view, t_s=i / FPS, foveation=lay) if lay is not None else source
            render_ms.append((time.perf_counter() - t0) * 1000 if lay is not None else np.nan)
            pending.append(source)
            decoded = fixed.push(frame, i)
            crf.push(frame, i)
            if decoded is not None:
                src = pending.pop(0)
                shown = foveation.unpack(decoded, lay) if lay is not None else decoded
                for k in range(2):
                    eye = np.s_[:, k * eye_w : (k + 1) * eye_w]
                    centre.add(shown[eye][rows_c, cols_c], src[eye][rows_c, cols_c])
                    whole.add(shown[eye], src[eye])
        if lay is None:  # time the whole render alone (the loop above rendered it once per pose)
            for i, pose in enumerate(poses[:10]):
                t0 = time.perf_counter()
                renderer.render(pose, view, t_s=i / FPS)
                render_ms.append((time.perf_counter() - t0) * 1000)
        rows.append(
            {
                "headset": name,
                "mode": mode,
                "size": f"{w}x{h}",
                "pixels": w * h,
                "render_ms": float(np.nanmedian(render_ms)),
                "encode_ms": float(np.median(fixed.encode_ms)),
                "kbps": fixed.kbps,
                "psnr_centre": centre.db,
                "psnr_whole": whole.db,
                "kbps_crf": crf.kbps,
            }
        )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--trace", type=Path, default=DEFAULT_TRACE)
    ap.add_argument("--bitrate-kbps", type=int, default=8000, help="the fixed bitrate of both streams (8000)")
    ap.add_argument("--backend", default="auto", choices=["auto", "egl", "osmesa"])
    ap.add_argument("--headsets", nargs="+", default=[h[0] for h in HEADSETS], choices=[h[0] for h in HEADSETS])
    args = ap.parse_args()
    if not args.trace.is_file():
        print(f"bench_foveation: no trace at {args.trace} (give --trace)", file=sys.stderr)
        return 2
    import assets
    from server.render.renderer import Renderer

    poses = _poses(args.trace, args.frames)
    rows: list[dict] = []
    with Renderer(assets.default_asset_path(), backend=args.backend, tag=True) as renderer:
        gl = renderer.gl_renderer
        for name, w, h in HEADSETS:
            if name in args.headsets:
                rows += run_size(renderer, name, w, h, poses, args.bitrate_kbps)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"machine: {os.cpu_count()} CPUs, load average {load}; GL: {gl}; {args.frames} frames of {args.trace.name} "
        f"at {FPS} fps, libx264 at {args.bitrate_kbps} kbit/s (and CRF 23); medians"
    )
    head = (
        f"{'headset':13} {'mode':9} {'encoded':>10} {'pixels':>6} {'render':>7} {'encode':>7} {'kbit/s':>7} "
        f"{'PSNR ctr':>8} {'PSNR eye':>8} {'kbit/s@crf':>10}"
    )
    print(head)
    by = {(r["headset"], r["mode"]): r for r in rows}
    for r in rows:
        base = by[(r["headset"], "whole")]
        print(
            f"{r['headset']:13} {r['mode']:9} {r['size']:>10} {r['pixels'] / base['pixels']:6.2f} "
            f"{r['render_ms']:7.1f} {r['encode_ms']:7.1f} {r['kbps']:7.0f} {r['psnr_centre']:8.2f} "
            f"{r['psnr_whole']:8.2f} {r['kbps_crf']:10.0f}"
        )
    print("saved by foveation (foveated / whole):")
    for name, _, _ in HEADSETS:
        if (name, "foveated") in by:
            f, b = by[(name, "foveated")], by[(name, "whole")]
            print(
                f"  {name}: pixels {f['pixels'] / b['pixels']:.2f}x, encode {f['encode_ms'] / b['encode_ms']:.2f}x, "
                f"bitrate at CRF 23 {f['kbps_crf'] / b['kbps_crf']:.2f}x; centre PSNR at {args.bitrate_kbps} kbit/s "
                f"{f['psnr_centre']:.2f} vs {b['psnr_centre']:.2f} dB"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
