"""Which stream serves the viewer best: the seen-picture score (docs/replay.md) of the adaptive stream against a grid
of fixed settings, and of the predictors and reprojection methods, for the headset classes.

    python -m benchmarks.seen_grid [--classes quest3,hololens2] [--parts grid,adaptive,predictors]
        [--duration 16] [--warmup 4] [--samples 12] [--scales 0.125,0.25,0.5] [--foveation on,off] [--out DIR]

As root: like benchmarks.network it re-runs itself in a loopback-only network namespace (the 80 ms round trip of the
predictor part is made there, headset/network_faults.py). Each run is a fresh ``vvcast serve`` and one ``vvcast
replay --score`` of ``--warmup + --duration`` s of HoloLens trace 2 (the trace the network benchmark uses) at the
class's request (two eyes, H.264), scored after the live part with ``--samples`` samples of the window at the
display's refresh rate (``--display-hz``: a fixed cell at a lower frame rate holds each frame for several refreshes,
as the headset does). Parts:

- ``grid``: ``--no-adapt`` at each frame rate of the class (the display rate, 3/4 and 1/2 of it) x each ``--scales``
  x foveation on / off;
- ``adaptive``: the quality controller's own choice (adapt on, ``--prefer`` framerate or resolution, foveation
  ``--adaptive-foveation``, default as a headset asks: on; these two apply to every adapting run below);
- ``predictors``: the HoloLens 2 class at one fixed setting the box holds (60 fps, scale 0.25, foveation off),
  with ``kalman``, ``baseline`` and ``cv``, at the default network and at 80 ms round trip (+- 10 ms), each scored
  with rotation reprojection and rescored without any (``vvcast score --reprojection none``);
- ``viewport``: the adaptive stream with whole eyes (rotation reprojection, as before content boxes) against
  content boxes (``--content-viewport``), with rotation and with depth reprojection, ``--repeat`` interleaved
  triples: frame rate, content density (video pixels per eye pixel of area on the content), FLIP (its frame rates
  need a window past the quality controller's first steps from the size asked for: docs/measurements.md runs it
  with ``--duration 24 --warmup 3 --settle 10 --samples 16``);
- ``depth``: content boxes with depth reprojection (``--reprojection depth``) at the default network and at 80 ms
  round trip, each rescored with rotation reprojection (the same frames): ``kalman`` on the adapting stream (the
  stream as a headset gets it: depth against rotation, holes), and ``kalman`` and ``baseline`` on one fixed stream
  per class (``--no-adapt`` at the class's ``boxes_scale``, what the adapting stream settles at), so that the
  predictor is all that differs between those two; kalman is judged no worse than baseline on the samples both
  runs took at the same trace times, paired (the samples differ by far more than the predictors do);
- ``cap``: whole eyes against content boxes under a 3 Mbit/s cap on the link.

The table gives per run the frames shown per second, the stream, and the score (FLIP mean, PSNR-Y, holes, the
registration p50 / p95); then, per class, the best fixed setting that holds the headset's own reprojection floor
(half the display rate), and whether the adaptive stream comes within 10 % of its FLIP mean. Run JSONs go to
``--out``; ``results.json`` has every row.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from headset.network_faults import (
    HOLOLENS2,
    QUEST3,
    Condition,
    Network,
    cap_rule,
    free_port,
    reexec_in_namespace,
    run_condition,
)

ROOT = Path(__file__).resolve().parent.parent
TRACE = ROOT.parent / "shared" / "traces" / "hololens" / "2.csv"
#: the adaptive stream must come within this factor of the best fixed setting's FLIP mean
WITHIN = 1.10
#: a fixed setting counts only when it shows at least this share of the display rate (the headset's reprojection
#: needs half of it)
FLOOR_SHARE = 0.5
PREDICTORS = ("kalman", "baseline", "cv")
#: the parts whose runs are rescored with another reprojection method, and which
RESCORE = {"predictors": "none", "depth": "rotation"}


@dataclass(frozen=True)
class HeadsetClass:
    """A headset class's request: the replay options (two eyes, H.264, the display rate) and the display rate."""

    name: str
    replay: list[str]
    display_hz: float
    #: the depth part's fixed content-box budget (a scale this box holds at the display rate, what the adapting
    #: stream settles at), so that only the predictor differs between its kalman and baseline runs
    boxes_scale: float

    def fps_levels(self) -> list[float]:
        return [self.display_hz, self.display_hz * 0.75, self.display_hz * 0.5]


CLASSES = {
    "quest3": HeadsetClass("Quest 3", QUEST3, 72.0, 0.125),
    "hololens2": HeadsetClass("HoloLens 2", HOLOLENS2, 60.0, 0.3),
}


def _score_args(k: HeadsetClass, duration_s: float, samples: int) -> list[str]:
    every = max(1, round(duration_s * k.display_hz / samples))
    return ["--score", "--score-every", str(every), "--display-hz", f"{k.display_hz:g}"]


@dataclass(frozen=True)
class Adaptive:
    """How the adapting runs ask: ``hello.prefer`` and the foveation (auto: on, as a headset asks)."""

    prefer: str = "framerate"
    foveation: str = "auto"

    def args(self) -> list[str]:
        return ["--prefer", self.prefer, "--foveation", self.foveation]

    def tag(self) -> str:
        return f"{self.prefer}" + ("" if self.foveation == "auto" else f"-fov{self.foveation}")


def grid_score_args(k: HeadsetClass, duration_s: float, samples: int, settle_s: float) -> list[str]:
    """A fixed run's scoring options: it starts ``settle_s`` into the trace (the adapting runs' longer warm-up)."""
    return [*_score_args(k, duration_s, samples), "--start", f"{settle_s:g}"]


def conditions(
    key: str,
    parts: set[str],
    scales: list[float],
    foveation: list[str],
    duration_s: float,
    samples: int,
    repeat: int,
    adaptive: Adaptive = Adaptive(),
    window: tuple[float, float] = (3.0, 5.0),
) -> list[tuple[str, Condition]]:
    """(part, condition) of one class, in the order they run. ``window``: (warm-up, settle) s: a fixed cell starts
    ``settle`` s into the trace, an adapting run at its start with ``settle`` s more warm-up to find its setting, so
    that every run scores the same stretch of the trace."""
    k = CLASSES[key]
    warmup_s, settle_s = window
    # the later --duration / --warmup win over run_condition's own (argparse keeps the last)
    settle = ["--duration", f"{duration_s + warmup_s + settle_s:g}", "--warmup", f"{warmup_s + settle_s:g}"]
    score = _score_args(k, duration_s, samples) + adaptive.args() + settle
    out: list[tuple[str, Condition]] = []
    if "grid" in parts:
        for fps in k.fps_levels():
            for scale in scales:
                for fov in foveation:
                    name = f"{key}-{fps:g}fps-s{scale:g}-fov{fov}"
                    what = f"{k.name} fixed {fps:g} fps, scale {scale:g}, foveation {fov}"
                    replay = [*k.replay, "--fps", f"{fps:g}", "--scale", f"{scale:g}", "--no-adapt"]
                    grid_score = grid_score_args(k, duration_s, samples, settle_s)
                    out.append(("grid", Condition(name, what, [*replay, "--foveation", fov, *grid_score])))
    if "adaptive" in parts:
        for i in range(repeat):
            name = f"{key}-adaptive-{adaptive.tag()}" + (f"-{i + 1}" if i else "")
            what = f"{k.name} adaptive, prefer {adaptive.prefer}, foveation {adaptive.foveation}"
            out.append(("adaptive", Condition(name, what, [*k.replay, *score])))
    if "predictors" in parts and key == "hololens2":
        # one fixed stream the box holds at the display rate, so that only the predictor differs between runs
        fixed = [*k.replay, "--no-adapt", "--scale", "0.25", "--foveation", "off"]
        fixed += grid_score_args(k, duration_s, samples, settle_s)
        for predictor in PREDICTORS:
            here = Condition(f"{key}-{predictor}", f"{k.name} {predictor}", fixed, predictor=predictor)
            out.append(("predictors", here))
            what = f"{k.name} {predictor}, RTT 80 +- 10 ms"
            rtt = Condition(f"{key}-{predictor}-rtt80", what, fixed, delay_ms=40.0, jitter_ms=5.0, predictor=predictor)
            out.append(("predictors", rtt))
    if "viewport" in parts:
        for i in range(repeat):
            n = f"-{i + 1}" if i else ""
            out.append(("viewport", Condition(f"{key}-eyes{n}", f"{k.name} whole eyes", [*k.replay, *score])))
            boxes = [*k.replay, "--content-viewport", *score]
            out.append(("viewport", Condition(f"{key}-boxes{n}", f"{k.name} content boxes", boxes)))
            # and the issue's whole change: the boxes with the depth reprojection that comes with them
            depth = [*k.replay, "--content-viewport", "--reprojection", "depth", *score]
            out.append(("viewport", Condition(f"{key}-boxes-depth{n}", f"{k.name} content boxes, depth", depth)))
    if "depth" in parts:
        boxes_depth = [*k.replay, "--content-viewport", "--reprojection", "depth"]
        # the stream as a headset gets it (adapting): depth against rotation on the same frames, and the holes
        adapting = [*boxes_depth, *score]
        # and one fixed stream, as in the predictors part, for kalman against baseline: an adapting stream settles at
        # a size that differs from run to run, and the density, not the predictor, then set FLIP
        # (docs/measurements.md, 2026-12-24, "kalman against baseline")
        fixed = [*boxes_depth, "--no-adapt", "--scale", f"{k.boxes_scale:g}"]
        fixed += grid_score_args(k, duration_s, samples, settle_s)
        runs = [("depth", "kalman", adapting, "")] + [
            ("depth-fixed", p, fixed, ", fixed") for p in ("kalman", "baseline")
        ]
        for tag, predictor, args, note in runs:
            what = f"{k.name} boxes, depth, {predictor}{note}"
            out.append(("depth", Condition(f"{key}-{tag}-{predictor}", what, args, predictor=predictor)))
            rtt = Condition(
                f"{key}-{tag}-{predictor}-rtt80",
                f"{what}, RTT 80",
                args,
                delay_ms=40.0,
                jitter_ms=5.0,
                predictor=predictor,
            )
            out.append(("depth", rtt))
    if "cap" in parts:
        cap = [cap_rule(3)]
        out.append(("cap", Condition(f"{key}-eyes-cap3", f"{k.name} whole eyes, 3 Mbit/s", [*k.replay, *score], cap)))
        boxes = [*k.replay, "--content-viewport", *score]
        out.append(("cap", Condition(f"{key}-boxes-cap3", f"{k.name} content boxes, 3 Mbit/s", boxes, cap)))
    return out


def seen_row(part: str, c: Condition, measured: dict[str, Any], run: Path) -> dict[str, Any]:
    """One table row: what the replay measured and its summary.seen."""
    row: dict[str, Any] = {"part": part, "name": c.name, "what": c.what}
    if "error" in measured:
        return row | {"error": measured["error"]}
    data = json.loads(run.read_text())
    seen = data["summary"].get("seen") or {}
    row |= {k: measured.get(k) for k in ("fps", "stream", "scale", "m2p_p50", "m2p_p95", "dropped_late")}
    row |= {k: seen.get(k) for k in ("flip_mean", "psnr_db", "holes_pct", "reg_px_p50", "reg_px_p95")}
    row["content_density"] = seen.get("content_density")
    row |= {"frames_scored": seen.get("frames_scored"), "score_s": seen.get("score_s")}
    row["samples"] = sample_flips(data.get("seen_frames") or [])
    return row


def sample_flips(seen_frames: list[dict[str, Any]]) -> list[list[float]]:
    """``[trace_t_s, FLIP mean of its eyes]`` of each scored sample that showed content (a sample with none scores
    0 in every run and tells runs nothing apart), for :func:`paired_no_worse`."""
    out = []
    for s in seen_frames:
        eyes = [e for e in s.get("eyes", []) if e.get("flip_mean") is not None]
        if s.get("trace_t_s") is None or not eyes or not any(e.get("content_px") for e in eyes):
            continue
        out.append([float(s["trace_t_s"]), float(statistics.fmean(e["flip_mean"] for e in eyes))])
    return out


#: a paired comparison needs at least this many samples of the same trace times
MIN_PAIRS = 5
#: standard errors of the paired difference's mean that one run's FLIP may lie above the other's and still count as
#: no worse (a one-sided test at about 97.5 %)
PAIRED_SE = 2.0


@dataclass(frozen=True)
class Paired:
    """Two runs' FLIP over the samples at the same trace times (s): their means, the difference's mean (a - b) and
    its standard error, and how many pairs."""

    a_mean: float
    b_mean: float
    diff_mean: float
    diff_se: float
    pairs: int

    @property
    def no_worse(self) -> bool:
        """``a`` no worse than ``b``: its mean not above, or above by no more than :data:`PAIRED_SE` standard errors
        of the difference (the runs' own noise cannot tell them apart)."""
        return self.diff_mean <= max(0.0, PAIRED_SE * self.diff_se)


def paired_no_worse(a: list[list[float]], b: list[list[float]]) -> Paired | None:
    """Run ``a``'s per-sample FLIP (:func:`sample_flips`) against ``b``'s at the trace times both scored (within
    1 ms); None with fewer than :data:`MIN_PAIRS` pairs. Both runs of a fixed stream show the same content along the
    same poses at the same trace times, so the pairs take out what the samples differ by, which dwarfs what the
    predictor changes (docs/measurements.md, "kalman against baseline, paired")."""
    b_at = {round(t * 1000.0): f for t, f in b}
    pairs = [(f, b_at[round(t * 1000.0)]) for t, f in a if round(t * 1000.0) in b_at]
    if len(pairs) < MIN_PAIRS:
        return None
    diffs = [x - y for x, y in pairs]
    se = statistics.stdev(diffs) / math.sqrt(len(diffs))
    return Paired(
        statistics.fmean(x for x, _ in pairs),
        statistics.fmean(y for _, y in pairs),
        statistics.fmean(diffs),
        se,
        len(pairs),
    )


def rescore(run: Path, method: str) -> dict[str, Any]:
    """The run rescored with another reprojection method (``vvcast score --reprojection``), its summary.seen."""
    out = run.with_name(f"{run.stem}-{method}.json")
    cmd = [sys.executable, "-m", "server.cli", "score", str(run), "--reprojection", method, "--out", str(out), "-q"]
    subprocess.run(cmd, check=True, cwd=ROOT)
    return json.loads(out.read_text())["summary"]["seen"]


def best_fixed(rows: list[dict[str, Any]], key: str) -> dict[str, Any] | None:
    """The grid cell of class ``key`` with the lowest FLIP mean among those that hold the reprojection floor."""
    k = CLASSES[key]
    cells = [
        r
        for r in rows
        if r["part"] == "grid"
        and r["name"].startswith(key + "-")
        and r.get("flip_mean") is not None
        and (r.get("fps") or 0.0) >= FLOOR_SHARE * k.display_hz
    ]
    return min(cells, key=lambda r: r["flip_mean"], default=None)


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def print_table(rows: list[dict[str, Any]]) -> None:
    print(
        f"\n{'run':34} {'fps':>5} {'stream':>24} {'FLIP':>7} {'PSNR':>6} {'holes':>6} {'reg50':>6} {'reg95':>6} "
        f"{'n':>3} {'score s':>7} {'density':>7}"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['name']:34} ERROR {r['error']}")
            continue
        print(
            f"{r['name']:34} {_fmt(r['fps'], '5.1f')} {str(r['stream']):>24} {_fmt(r['flip_mean'], '7.4f')} "
            f"{_fmt(r['psnr_db'], '6.2f')} {_fmt(r['holes_pct'], '6.2f')} {_fmt(r['reg_px_p50'], '6.1f')} "
            f"{_fmt(r['reg_px_p95'], '6.1f')} {_fmt(r['frames_scored'], '3d')} {_fmt(r['score_s'], '7.1f')} "
            f"{_fmt(r.get('content_density'), '7.4f')}"
        )
        if "rescored" in r:
            n = r["rescored"]
            print(
                f"{'  ... rescored: ' + n['method']:34} {'':5} {'':>24} {_fmt(n.get('flip_mean'), '7.4f')} "
                f"{_fmt(n.get('psnr_db'), '6.2f')} {_fmt(n.get('holes_pct'), '6.2f')} "
                f"{_fmt(n.get('reg_px_p50'), '6.1f')} {_fmt(n.get('reg_px_p95'), '6.1f')}"
            )


def verdicts(rows: list[dict[str, Any]], keys: list[str]) -> int:
    """Per class: the best fixed cell and the adaptive stream against it; the count of failures."""
    failed = 0
    print()
    for key in keys:
        best = best_fixed(rows, key)
        adaptive = [
            r for r in rows if r["part"] == "adaptive" and r["name"].startswith(key) and r.get("flip_mean") is not None
        ]
        if best is None or not adaptive:
            continue
        floor = FLOOR_SHARE * CLASSES[key].display_hz
        for a in adaptive:
            ok = a["flip_mean"] <= WITHIN * best["flip_mean"] and (a.get("fps") or 0.0) >= floor
            failed += not ok
            print(
                f"{'PASS' if ok else 'FAIL'}  {CLASSES[key].name}: adaptive FLIP {a['flip_mean']:.4f} at "
                f"{a['fps']:.1f} fps against the best fixed {best['name']} {best['flip_mean']:.4f} at "
                f"{best['fps']:.1f} fps ({a['flip_mean'] / best['flip_mean']:.2f}x; within {WITHIN:.2f}x, "
                f">= {floor:g} fps)"
            )
    return failed


#: content boxes' targets: frame rate (fps) per class, density and FLIP against whole eyes
BOX_FPS = {"quest3": 68.0, "hololens2": 57.0}
BOX_DENSITY = 3.0
BOX_FLIP = 0.7


def _median(values: list[Any]) -> float | None:
    present = [v for v in values if v is not None]
    return float(statistics.median(present)) if present else None


def viewport_verdicts(rows: list[dict[str, Any]], keys: list[str]) -> list[tuple[str, bool]]:
    """Content boxes against whole eyes (medians over the pairs), depth against rotation, kalman against
    baseline, the holes, and the bitrate cap: (what, held) for each measured."""
    out: list[tuple[str, bool]] = []
    ok_rows = [r for r in rows if "error" not in r]

    def med(prefix: str, field: str) -> float | None:
        """The median over the viewport part's pairs (``prefix``, ``prefix-2``, ...), not the cap part's runs."""
        pair = re.compile(re.escape(prefix) + r"(-\d+)?")
        return _median([r.get(field) for r in ok_rows if r["part"] == "viewport" and pair.fullmatch(r["name"])])

    def get(name: str) -> dict[str, Any] | None:
        return next((r for r in ok_rows if r["name"] == name), None)

    def ratio(what: str, a: float | None, b: float | None, bound: float, above: bool = False) -> None:
        if a is None or not b:
            return
        r = a / b
        held = r >= bound if above else r <= bound
        out.append((f"{what}: {a:.4f} / {b:.4f} = {r:.2f}x {'>=' if above else '<='} {bound:g}x", held))

    for key in keys:
        label = CLASSES[key].name
        for run, what in (("boxes", "boxes"), ("boxes-depth", "boxes with depth reprojection")):
            fps = med(f"{key}-{run}", "fps")
            if fps is not None:
                out.append((f"{label} {what} {fps:.1f} fps >= {BOX_FPS[key]:g}", fps >= BOX_FPS[key]))
            density = (med(f"{key}-{run}", "content_density"), med(f"{key}-eyes", "content_density"))
            ratio(f"{label} content density, {what} / whole eyes", *density, BOX_DENSITY, above=True)
            flip = (med(f"{key}-{run}", "flip_mean"), med(f"{key}-eyes", "flip_mean"))
            ratio(f"{label} FLIP, {what} / whole eyes", *flip, BOX_FLIP)
        for net, holes_max in (("", 1.0), ("-rtt80", 3.0)):
            where = f"{label} {'80 ms RTT' if net else 'default network'}"
            for tag, note in (("depth", ""), ("depth-fixed", " (fixed stream)")):
                k_run = get(f"{key}-{tag}-kalman{net}")
                if k_run is None:
                    continue
                if net:
                    rot = k_run["rescored"]
                    reg = (k_run.get("reg_px_p95"), rot.get("reg_px_p95"))
                    ratio(f"{where}{note}: registration p95, depth / rotation", *reg, 0.6)
                    ratio(f"{where}{note}: FLIP, depth / rotation", k_run.get("flip_mean"), rot.get("flip_mean"), 0.85)
                holes = k_run.get("holes_pct")
                if holes is not None:
                    out.append((f"{where}{note}: holes {holes:.2f} % <= {holes_max:g} %", holes <= holes_max))
            k_run, b_run = get(f"{key}-depth-fixed-kalman{net}"), get(f"{key}-depth-fixed-baseline{net}")
            if k_run is not None and b_run is not None:
                out.extend(kalman_against_baseline(f"{where} (fixed stream)", k_run, b_run))
        e_cap, b_cap = get(f"{key}-eyes-cap3"), get(f"{key}-boxes-cap3")
        if e_cap is not None and b_cap is not None:
            ratio(f"{label} 3 Mbit/s: FLIP, boxes / whole eyes", b_cap.get("flip_mean"), e_cap.get("flip_mean"), 1.0)
    return out


def kalman_against_baseline(where: str, k_run: dict[str, Any], b_run: dict[str, Any]) -> list[tuple[str, bool]]:
    """kalman no worse than baseline on the same fixed stream: paired over the samples of the same trace times
    (:func:`paired_no_worse`) where both runs have them, else the runs' FLIP means (kalman / baseline <= 1x)."""
    paired = paired_no_worse(k_run.get("samples") or [], b_run.get("samples") or [])
    if paired is None:
        k, b = k_run.get("flip_mean"), b_run.get("flip_mean")
        if k is None or not b:
            return []
        return [(f"{where}: depth FLIP, kalman / baseline: {k:.4f} / {b:.4f} = {k / b:.2f}x <= 1x", k / b <= 1.0)]
    p = paired
    what = (
        f"{where}: depth FLIP, kalman / baseline over {p.pairs} paired samples: {p.a_mean:.4f} / {p.b_mean:.4f} = "
        f"{p.a_mean / p.b_mean:.3f}x, difference {p.diff_mean:+.5f} (standard error {p.diff_se:.5f}) <= "
        f"max(0, {PAIRED_SE:g} SE)"
    )
    return [(what, p.no_worse)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--classes", default="quest3,hololens2", help="comma-separated: quest3, hololens2")
    ap.add_argument(
        "--parts",
        default="grid,adaptive,predictors",
        help="comma-separated: grid, adaptive, predictors, viewport, depth, cap (default grid,adaptive,predictors)",
    )
    ap.add_argument("--duration", type=float, default=16.0, help="measured seconds per run (16)")
    ap.add_argument("--warmup", type=float, default=4.0, help="settle seconds left out (4)")
    ap.add_argument("--samples", type=int, default=12, help="scored samples per run (12)")
    ap.add_argument(
        "--settle", type=float, default=5.0,
        help="adapting runs' extra warm-up, and how far into the trace the fixed cells start (5): the same stretch",
    )  # fmt: skip
    ap.add_argument("--scales", default="0.125,0.25,0.5", help="the grid's scales (0.125,0.25,0.5)")
    ap.add_argument("--foveation", default="on,off", help="the grid's foveation settings (on,off)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of the adaptive stream, triples of viewport (1)")
    ap.add_argument(
        "--prefer", choices=("framerate", "resolution"), default="framerate", help="the adapting runs' hello.prefer"
    )
    ap.add_argument(
        "--adaptive-foveation", choices=("auto", "on", "off"), default="auto", help="the adapting runs' foveation"
    )
    ap.add_argument("--only", default=None, help="comma-separated run names (after the other selections)")
    ap.add_argument(
        "--with", dest="earlier", type=Path, action="append", default=[],
        help="an earlier run's results.json whose rows join the table and the verdicts (e.g. the grid's)",
    )  # fmt: skip
    ap.add_argument(
        "--serve", default="", help="more `vvcast serve` options for every run, as one string ('--mesh-lod-error-px 2')"
    )
    ap.add_argument(
        "--replay", default="", help="more `vvcast replay` options for every run, as one string ('--scale 0.25')"
    )
    ap.add_argument("--trace", type=Path, default=TRACE)
    ap.add_argument("--out", type=Path, default=None, help="where the run JSONs go (default: a temporary dir)")
    args = ap.parse_args(argv)
    code = reexec_in_namespace("benchmarks.seen_grid", sys.argv[1:] if argv is None else argv, ROOT)
    if code is not None:
        return code
    keys = [k for k in args.classes.split(",") if k]
    unknown = [k for k in keys if k not in CLASSES]
    if unknown:
        print(f"benchmarks.seen_grid: --classes: unknown {', '.join(unknown)} (choose from quest3, hololens2)")
        return 2
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="vvcast-seen-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = set(args.parts.split(","))
    scales = [float(s) for s in args.scales.split(",")]
    foveation = args.foveation.split(",")
    only = set(args.only.split(",")) if args.only else None
    earlier = [r for path in args.earlier for r in json.loads(path.read_text())]
    rows: list[dict[str, Any]] = []
    for key in keys:
        adaptive = Adaptive(args.prefer, args.adaptive_foveation)
        window = (args.warmup, args.settle)
        for part, c in conditions(
            key, parts, scales, foveation, args.duration, args.samples, args.repeat, adaptive, window
        ):
            if only and c.name not in only:
                continue
            if args.serve:
                c = dataclasses.replace(c, serve=[*c.serve, *shlex.split(args.serve)])
            if args.replay:
                c = dataclasses.replace(c, replay=[*c.replay, *shlex.split(args.replay)])
            name = c.name
            Network().clear()
            measured = run_condition(
                c, args.trace, args.duration, args.warmup, out_dir, port=free_port(), cwd=ROOT, nice=False, after_s=600
            )
            row = seen_row(part, c, measured, out_dir / f"{name}.json")
            if part in RESCORE and "error" not in row:
                row["rescored"] = {"method": RESCORE[part]} | rescore(out_dir / f"{name}.json", RESCORE[part])
            rows.append(row)
            print(json.dumps(row, default=str), flush=True)
            (out_dir / "results.json").write_text(json.dumps(rows, indent=1, default=str))
    rows = earlier + rows
    print_table(rows)
    failed = verdicts(rows, keys)
    for what, held in viewport_verdicts(rows, keys):
        failed += not held
        print(f"{'PASS' if held else 'FAIL'}  {what}")
    print(f"\n(run JSONs in {out_dir})")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
