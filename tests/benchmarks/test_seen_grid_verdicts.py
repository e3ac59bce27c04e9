"""benchmarks.seen_grid's content-box verdicts: boxes against whole eyes from the viewport part's pairs only (the cap
part's runs, named ``KEY-boxes-cap3``, are judged on their own)."""

from __future__ import annotations

from benchmarks.seen_grid import sample_flips, viewport_verdicts


def _row(part: str, name: str, fps: float, flip: float, density: float) -> dict:
    return {"part": part, "name": name, "fps": fps, "flip_mean": flip, "content_density": density}


def test_boxes_against_eyes_take_the_viewport_pairs_not_the_capped_runs() -> None:
    rows = [
        _row("viewport", "hololens2-eyes", 58.0, 0.010, 0.10),
        _row("viewport", "hololens2-boxes", 58.0, 0.006, 0.40),
        _row("viewport", "hololens2-eyes-2", 58.0, 0.010, 0.10),
        _row("viewport", "hololens2-boxes-2", 56.0, 0.008, 0.20),
        _row("cap", "hololens2-eyes-cap3", 50.0, 0.020, 0.01),
        _row("cap", "hololens2-boxes-cap3", 10.0, 0.001, 9.00),
    ]
    held = dict(viewport_verdicts(rows, ["hololens2"]))
    fps = next(k for k in held if k.startswith("HoloLens 2 boxes"))
    assert fps.startswith("HoloLens 2 boxes 57.0 fps") and held[fps]  # the median of 58 and 56, not the capped 10
    density = next(k for k in held if "content density" in k)
    assert "0.3000 / 0.1000 = 3.00x" in density and held[density]
    flip = next(k for k in held if k.startswith("HoloLens 2 FLIP, boxes /"))
    assert "0.0070 / 0.0100 = 0.70x" in flip and held[flip]
    cap = next(k for k in held if "3 Mbit/s" in k)
    assert "0.0010 / 0.0200" in cap and held[cap]
    assert not any("depth reprojection" in k for k in held)  # no such runs: no such verdicts


def test_boxes_with_depth_are_judged_on_their_own_runs() -> None:
    rows = [
        _row("viewport", "quest3-eyes", 70.0, 0.010, 0.04),
        _row("viewport", "quest3-boxes", 69.0, 0.008, 0.10),
        _row("viewport", "quest3-boxes-depth", 66.0, 0.006, 0.13),
        _row("viewport", "quest3-eyes-2", 70.0, 0.010, 0.04),
        _row("viewport", "quest3-boxes-2", 69.0, 0.008, 0.10),
        _row("viewport", "quest3-boxes-depth-2", 68.0, 0.007, 0.11),
    ]
    held = dict(viewport_verdicts(rows, ["quest3"]))
    fps = next(k for k in held if k.startswith("Quest 3 boxes with depth reprojection"))
    assert "67.0 fps >= 68" in fps and not held[fps]
    flip = next(k for k in held if k.startswith("Quest 3 FLIP, boxes with depth"))
    assert "0.0065 / 0.0100 = 0.65x" in flip and held[flip]
    rotation = next(k for k in held if k.startswith("Quest 3 FLIP, boxes /"))
    assert "0.0080 / 0.0100" in rotation and not held[rotation]


def _depth_row(name: str, flip: float, reg95: float, rot_flip: float, rot_reg95: float, holes: float) -> dict:
    rescored = {"method": "rotation", "flip_mean": rot_flip, "reg_px_p95": rot_reg95}
    return {"part": "depth", "name": name, "flip_mean": flip, "reg_px_p95": reg95, "holes_pct": holes} | {
        "rescored": rescored
    }


def test_kalman_against_baseline_takes_the_fixed_stream_and_depth_against_rotation_both() -> None:
    rows = [
        # the adapting stream: settled at another size than the fixed runs, so its FLIP is not the predictor's
        _depth_row("quest3-depth-kalman-rtt80", 0.0068, 0.5, 0.0086, 16.0, 0.4),
        _depth_row("quest3-depth-fixed-kalman-rtt80", 0.0081, 0.7, 0.0088, 6.7, 0.01),
        _depth_row("quest3-depth-fixed-baseline-rtt80", 0.0082, 2.0, 0.0149, 41.0, 0.03),
    ]
    held = dict(viewport_verdicts(rows, ["quest3"]))
    kb = [k for k in held if "kalman / baseline" in k]
    assert len(kb) == 1 and "(fixed stream)" in kb[0] and "0.0081 / 0.0082" in kb[0] and held[kb[0]]
    flips = {k: v for k, v in held.items() if "FLIP, depth / rotation" in k}
    assert len(flips) == 2  # the adapting stream's and the fixed one's, both shown
    adapting = next(k for k in flips if "fixed" not in k)
    fixed = next(k for k in flips if "fixed" in k)
    assert "0.0068 / 0.0086" in adapting and held[adapting]
    assert "0.0081 / 0.0088 = 0.92x" in fixed and not held[fixed]
    assert sum("holes" in k for k in held) == 2 and all(held[k] for k in held if "holes" in k)


def _fixed(name: str, flip: float, samples: list[list[float]]) -> dict:
    return {"part": "depth", "name": name, "flip_mean": flip, "samples": samples}


def _kb(rows: list[dict]) -> tuple[str, bool]:
    held = dict(viewport_verdicts(rows, ["hololens2"]))
    (k,) = [k for k in held if "kalman / baseline" in k]
    return k, held[k]


def test_kalman_against_baseline_pairs_the_samples_of_the_same_trace_times() -> None:
    # the samples differ by far more than the predictors do: a tie whose mean kalman loses by the fourth digit
    base = [0.004, 0.009, 0.006, 0.012, 0.005, 0.008]
    noise = [+0.0002, -0.0001, +0.0003, -0.0002, +0.0001, 0.0]
    t = [8.0 + i for i in range(len(base))]
    kalman = [[ti, b + n] for ti, b, n in zip(t, base, noise, strict=True)]
    baseline = [[ti, b] for ti, b in zip(t, base, strict=True)]
    rows = [
        _fixed("hololens2-depth-fixed-kalman", 0.00742, kalman),
        _fixed("hololens2-depth-fixed-baseline", 0.0073, baseline),
    ]
    what, held = _kb(rows)
    assert "over 6 paired samples" in what and "1.007x" in what and held
    # the same kalman 4 % worse at every sample: the pairs show it, whatever the spread between samples
    worse = [[ti, b * 1.04] for ti, b in zip(t, base, strict=True)]
    what, held = _kb([_fixed("hololens2-depth-fixed-kalman", 0.0076, worse), rows[1]])
    assert "1.040x" in what and not held


def test_kalman_against_baseline_matches_trace_times_not_order_and_falls_back_without_pairs() -> None:
    baseline = [[8.0 + i, 0.005 + 0.001 * i] for i in range(6)]
    shuffled = [baseline[i] for i in (3, 0, 5, 1, 4, 2)]  # the same values, listed in another order
    rows = [
        _fixed("hololens2-depth-fixed-kalman", 0.0075, shuffled),
        _fixed("hololens2-depth-fixed-baseline", 0.0075, baseline),
    ]
    what, held = _kb(rows)
    assert "difference +0.00000" in what and held
    # four samples in common (under MIN_PAIRS): the runs' means decide, as before pairing
    rows[0]["samples"] = baseline[:4]
    rows[0]["flip_mean"] = 0.0076
    what, held = _kb(rows)
    assert "paired" not in what and "0.0076 / 0.0075 = 1.01x" in what and not held


def test_sample_flips_leave_out_samples_without_content_or_trace_time() -> None:
    frames = [
        {"trace_t_s": 8.0, "eyes": [{"flip_mean": 0.004, "content_px": 10}, {"flip_mean": 0.006, "content_px": 12}]},
        {"trace_t_s": 9.0, "eyes": [{"flip_mean": 0.0, "content_px": 0}, {"flip_mean": 0.0, "content_px": 0}]},
        {"trace_t_s": 10.0, "skipped": "no frame metadata"},
        {"eyes": [{"flip_mean": 0.004, "content_px": 10}]},  # a run scored before samples kept their trace time
    ]
    assert sample_flips(frames) == [[8.0, 0.005]]
