"""benchmarks/late_frames.py on run files written here: frames shown past their target by more than the bound are
counted (the warm-up and frames without a target left out), the scored samples split by lateness with their
registration, and a file that is not a run's JSON, or scoring data that is damaged, is one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.late_frames import late_frames, main
from headset.score.capture import FORMAT_VERSION
from headset.score.runfile import load_score_data


def _frame(shown_ms: float, target_ms: float | None, warmup: bool = False) -> dict:
    return {"shown_ms": shown_ms, "target_t_ms": target_ms, "warmup": warmup, "m2p_ms": 30.0}


def _run(tmp_path: Path) -> Path:
    frames = [_frame(500.0, 400.0, warmup=True), _frame(900.0, None)]  # neither counts
    frames += [_frame(1000.0 + 16.7 * i, 1000.0 + 16.7 * i - 5.0) for i in range(60)]  # on time
    frames += [_frame(2500.0 + 16.7 * i, 2500.0 + 16.7 * i - 35.0) for i in range(6)]  # 35 ms late, at 1.5 s
    seen = [
        {"picture": "000000.png", "eyes": [{"content_px": 10, "reg_px": 1.0}, {"content_px": 10, "reg_px": 3.0}]},
        {"picture": "000001.png", "eyes": [{"content_px": 10, "reg_px": 8.0}]},
        {"picture": "000002.png", "eyes": [{"content_px": 0, "reg_px": None}]},  # no content: not a sample
    ]
    run = tmp_path / "r.json"
    run.write_text(json.dumps({"frames": frames, "seen_frames": seen}))
    score = tmp_path / "r.score"
    score.mkdir()
    samples = [
        {"picture": f"00000{i}.png", "display_ms": d, "meta": {"target_t_ms": 1000.0}}
        for i, d in enumerate((1005.0, 1040.0, 1000.0))
    ]
    for sample in samples:
        (score / sample["picture"]).write_bytes(b"")  # the reader checks that each picture is there
    header = {"type": "vvcast-score", "version": FORMAT_VERSION, "eyes": [{}], "asset": {}, "display_hz": 60.0}
    lines = [{**header, "samples": len(samples)}, *samples]
    (score / "frames.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    return run


def test_late_frames_and_the_samples_registration(tmp_path: Path) -> None:
    run = _run(tmp_path)
    r = late_frames(json.loads(run.read_text()), load_score_data(run))
    assert (r.frames, r.late, r.late_seconds) == (66, 6, (1,))
    assert r.late_pct == pytest.approx(100 * 6 / 66)
    assert (r.samples, r.samples_late, r.reg_late_px, r.reg_on_time_px) == (2, 1, 8.0, 2.0)
    # a bound above the lateness: none late
    assert late_frames(json.loads(run.read_text()), None, late_ms=40.0).late == 0


def test_the_table_and_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path)
    assert main([str(run)]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    assert line.split()[:4] == ["r", "66", "6", "9.1"] and line.rstrip().endswith("1")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main([str(bad)]) == 2
    out = capsys.readouterr().out
    assert out.count("\n") == 2 and "bad.json: cannot read a run's JSON" in out


def test_damaged_scoring_data_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path)
    frames = run.with_suffix(".score") / "frames.jsonl"
    frames.write_text(frames.read_text()[:-20])  # cut short, as by a run killed while writing
    assert main([str(run)]) == 2
    out = capsys.readouterr().out
    assert out.count("\n") == 2 and "frames.jsonl: truncated" in out
