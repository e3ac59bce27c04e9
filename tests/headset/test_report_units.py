"""The replay report (headset.report, `vvcast report`) on made-up runs: the table holds the JSON's numbers,
the figures are drawn, runs lie side by side with their differences, events and stream settings are placed in time,
and bad input gives one clear line."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from report_check import assert_figures_drawn, assert_table_matches, figure_images, parse_page

from headset.report import label_runs, run_from_json, timeline, write_report
from server.cli import main


def _quality(k: int) -> dict[str, Any]:
    """``stats.quality`` as server/stream/quality.py sends it: the bitrate steps at 3 s, the size at 4 s."""
    small = k >= 4
    return {
        "scale": 0.75 if small else 1.0,
        "width": 480 if small else 640,
        "height": 360 if small else 480,
        "fps": 30,
        "bitrate_kbps": 2500 if k < 3 else 1500,
        "reason": "render over budget" if small else "start",
        "changes": int(small),
        "adapt": True,
        "asked": {"width": 640, "height": 480, "scale": 1.0, "fps": 30, "bitrate_kbps": [300, 50000]},
        "measured": {"fps": 29.0 + 0.1 * k},  # moves every second: not a settings change
    }


def _run(predictor: str = "kalman", seconds: float = 6.0, fps: float = 30.0, seed: int = 1) -> dict[str, Any]:
    """A replay's JSON as `vvcast replay --json` writes it, with numbers that move."""
    rng = np.random.default_rng(seed)
    t0 = 10_000.0
    frames = []
    for i in range(int(seconds * fps)):
        shown = t0 + 30.0 + i * 1000.0 / fps + rng.uniform(-3, 3)
        if 90 <= i < 96:  # a freeze
            continue
        m2p = 25.0 + 10.0 * np.sin(i / 20.0) + rng.uniform(0, 5)
        frames.append(
            {
                "frame": i + 1,
                "shown_ms": shown,
                "warmup": shown < t0 + 1000.0,
                "session": 0,
                "pose_t_ms": shown - m2p,
                "lookahead_ms": 26.0,
                "target_t_ms": shown - m2p + 26.0,
                "m2p_ms": m2p,
                "encoder_in_ms": shown - 4.0,
                "angle_error_deg": 0.3 + 0.1 * rng.random(),
                "position_error_m": 0.002 * rng.random(),
                "unpredicted_angle_error_deg": 1.0 + rng.random(),
                "unpredicted_position_error_m": 0.008 + 0.002 * rng.random(),
            }
        )
    stats = [
        {
            "type": "stats",
            "server_ms": 500.0 + k * 1000.0,
            "clock_offset_ms": t0 - 500.0 + 200.0 if k else None,  # the first: before the first pong
            "fps": 30.0,
            "bitrate_kbps": 1200.0 + 50.0 * k,
            "frames_dropped": k // 2,
            "predictor": predictor,
        }
        for k in range(int(seconds))
    ]
    summary = {
        "frames": len(frames),
        "fps": len(frames) / (seconds - 1.0),
        "window_s": seconds - 1.0,
        "window_ms": [t0 + 1000.0, t0 + seconds * 1000.0],
        "m2p_ms": {"p50": 25.2, "p95": 37.7, "mean": 26.0, "n": len(frames)},
        "m2p_split_ms": {"pose_to_encoder": {"p50": 21.0, "p95": 33.0}, "encoder_to_shown": {"p50": 4.0, "p95": 4.0}},
        "registration_error": {
            "angle_deg": {"mean": 0.35, "p95": 0.39, "n": 150},
            "position_m": {"mean": 0.001, "p95": 0.0019, "n": 150},
        },
        "prediction_error": {
            "angle_deg": {"mean": 0.2, "p95": 0.3, "n": 150},
            "position_m": {"mean": 0.0005, "p95": 0.001, "n": 150},
        },
        "unpredicted_error": {
            "angle_deg": {"mean": 1.5, "p95": 1.95, "n": 150},
            "position_m": {"mean": 0.009, "p95": 0.0099, "n": 150},
        },
        "frames_measured": len(frames),
        "frames_untagged": 0,
        "max_gap_ms": 233.3,
        "predictor": predictor,
        "trace": "2",
        "url": "http://127.0.0.1:8080",
        "sessions": ["a1"],
        "reconnects": [],
        "codec": "vp8",
        "width": 640,
        "height": 480,
        "server_fps": 30,
        "lat_ms": None,
        "clock": {"trace_start_s": 0.0, "client_start_ms": t0},
        "warmup_s": 1.0,
        "poses_sent": 360,
        "poses_unsent": 0,
        "server_errors": {},
        "aborted": None,
    }
    return {"frames": frames, "summary": summary, "stats": stats}


MUST_HAVE = [
    "predictor",
    "fps",
    "frames",
    "max_gap_ms",
    "m2p_ms.p50",
    "m2p_ms.p95",
    "registration_error.angle_deg.mean",
    "registration_error.position_m.mean",
    "unpredicted_error.angle_deg.mean",
    "ratio.angle",
    "ratio.position",
    "bitrate_kbps",
]


def test_one_run_table_and_figures(tmp_path: Path) -> None:
    data = _run()
    out = write_report([run_from_json(data)], tmp_path / "r.html")
    page = parse_page(out.read_text())
    assert_table_matches(page, [data], MUST_HAVE)
    assert_figures_drawn(figure_images(page))
    assert not any("−" in h for h in page.headers), "one run: no difference columns"


def test_timeline_places_frames_stats_gaps_and_events() -> None:
    data = _run()
    data["summary"]["reconnects"] = [{"lost_ms": 13_000.0, "back_ms": 13_800.0, "reason": "closed", "attempts": 2}]
    data["summary"]["network"] = [{"from_ms": 12_000.0, "to_ms": 14_000.0, "what": "2% loss"}]
    for k, m in enumerate(data["stats"]):
        m["quality"] = _quality(k)
    tl = timeline(run_from_json(data))
    assert tl.t_s[0] == pytest.approx(0.03, abs=0.004) and tl.end_s == pytest.approx(6.0)
    assert tl.gap_ms.max() == pytest.approx(7 * 1000.0 / 30, abs=7)  # the freeze: 6 frames missing
    assert tl.fps[2] == pytest.approx(30, abs=1) and tl.fps[3] < 25
    # the stats on the client clock through their offset; the first (no offset yet) through the next one's
    assert tl.stats_t_s[1] == pytest.approx(1.2) and tl.stats_t_s[0] == pytest.approx(0.2)
    assert np.isnan(tl.drops_per_s[0]) and tl.drops_per_s[2] == pytest.approx(1.0)
    assert [(t, q["width"], q["scale"]) for t, q in tl.settings] == [
        (pytest.approx(0.2), 640, 1.0),
        (pytest.approx(4.2), 480, 0.75),
    ]
    assert tl.target_kbps.tolist() == [2500, 2500, 2500, 1500, 1500, 1500]
    assert [(s.kind, s.start_s, s.end_s) for s in tl.spans] == [
        ("reconnect", pytest.approx(3.0), pytest.approx(3.8)),
        ("network", pytest.approx(2.0), pytest.approx(4.0)),
    ]
    assert tl.has_unpredicted
    # an older run's JSON without the no-prediction fields still draws
    for f in data["frames"]:
        del f["unpredicted_angle_error_deg"], f["unpredicted_position_error_m"]
    assert not timeline(run_from_json(data)).has_unpredicted


def test_two_runs_side_by_side_with_differences(tmp_path: Path) -> None:
    a, b = _run("kalman", seed=1), _run("baseline", seed=2)
    b["summary"]["m2p_ms"]["p50"] = 30.2
    b["summary"]["registration_error"]["angle_deg"]["mean"] = 0.95
    b["summary"]["stream"] = {
        "width": 480,
        "height": 360,
        "fps": 30,
        "scale": 0.75,
        "foveated": False,
        "bitrate_kbps": 1500,
        "adapt": True,
        "changes": 1,
        "reason": "render over budget",
        "asked": {"width": 640, "height": 480, "fps": 30},
    }
    for k, m in enumerate(b["stats"]):
        m["quality"] = _quality(k)
    paths = []
    for name, data in (("k", a), ("b", b)):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(data))
    out = tmp_path / "page.html"
    assert main(["report", *map(str, paths), "--out", str(out)]) == 0
    page = parse_page(out.read_text())
    assert_table_matches(page, [a, b], MUST_HAVE)
    assert "kalman" in page.headers and "baseline" in page.headers and "baseline − kalman" in page.headers
    text = out.read_text()
    row = text[text.index('<tr data-key="m2p_ms.p50">') :].split("</tr>")[0]
    assert 'data-diff="5.0"' in row and "+5.0 (+20%)" in row and "worse" in row
    row = text[text.index('<tr data-key="registration_error.angle_deg.mean">') :].split("</tr>")[0]
    assert "+0.600 (+171%)" in row
    assert "stream settings" in text
    assert (
        "480x360 @ 30 fps, scale 0.75, 1500 kbit/s, 1 change (last: render over budget); asked 640x480 @ 30 fps" in text
    )
    assert_figures_drawn(figure_images(page))


def test_labels_tell_runs_apart() -> None:
    runs = [run_from_json(_run("kalman")), run_from_json(_run("kalman"))]
    runs[1].data["summary"]["codec"] = "h264"
    label_runs(runs)
    assert [r.label for r in runs] == ["kalman · vp8", "kalman · h264"]
    same = [run_from_json(_run("cv"), source="/x/one.json"), run_from_json(_run("cv"), source="/x/two.json")]
    label_runs(same)
    assert [r.label for r in same] == ["cv (one)", "cv (two)"]


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    not_json = tmp_path / "x.json"
    not_json.write_text("{nope")
    assert main(["report", str(not_json), "--out", str(tmp_path / "o.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vvcast report:") and "x.json" in err and "not JSON" in err and len(err.splitlines()) == 1
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"rows": []}))
    assert main(["report", str(other), "--out", str(tmp_path / "o.html")]) == 2
    assert "not a replay's JSON" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing.json"), "--out", str(tmp_path / "o.html")]) == 2
    assert "cannot read" in capsys.readouterr().err
    good = tmp_path / "good.json"
    good.write_text(json.dumps(_run()))
    assert main(["report", str(good), "--out", str(tmp_path / "o.html"), "--label", "a", "--label", "b"]) == 2
    assert not (tmp_path / "o.html").exists()


def test_a_run_with_nothing_measured_still_reports(tmp_path: Path) -> None:
    data = copy.deepcopy(_run())
    data["frames"], data["stats"] = [], []
    page = parse_page(write_report([run_from_json(data)], tmp_path / "e.html").read_text())
    assert len(figure_images(page)) == 5
