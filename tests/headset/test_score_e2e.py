"""A short scored replay end to end: `vvcast replay --score` against `vvcast serve` (both as the commands a user runs,
real aiortc, Mesa rendering, a real HoloLens trace), then `vvcast score` rescoring the saved run without a server.
What must hold: the score is there and sane, and the client's rotation reprojection puts the shown content closer to
where the true pose's reference has it than no reprojection does (the head turns while the frames travel)."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from serve_kit import VVCAST, serve_subprocess

pytestmark = pytest.mark.slow

EYE = "320x208"  # a small HoloLens-2-shaped eye: a few seconds of FLIP for the whole run
DURATION_S = 12.0
EVERY = 30  # one display period in 30 at 60 Hz: two samples a second


@pytest.fixture(scope="module")
def server() -> Iterator[str]:
    """`vvcast serve` on a free 127.0.0.1 port (the default content: the demo); yields its URL."""
    with serve_subprocess() as url:
        yield url


def test_scored_replay_then_rescored_without_reprojection(server: str, hololens_dir: Path, tmp_path: Path) -> None:
    run, page = tmp_path / "run.json", tmp_path / "run.html"
    cmd = [VVCAST, "replay", str(hololens_dir / "1.csv"), "--url", server, "--duration", str(DURATION_S)]
    cmd += ["--views", "2", "--eye-size", EYE, "--fps", "60", "--score", "--score-every", str(EVERY)]
    cmd += ["--json", str(run), "--report", str(page)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "scored" in done.stdout and "seen picture" in done.stdout
    data = json.loads(run.read_text())
    seen = data["summary"]["seen"]
    window_s = data["summary"]["window_s"]
    # every display period in EVERY sampled from the warm-up's end: all of them scored (each shows some frame)
    assert seen["samples"] == pytest.approx(window_s * 60 / EVERY, abs=2)
    assert seen["frames_scored"] == seen["samples"] and seen["not_scored"] == {}
    assert seen["eyes"] == 2 and seen["reprojection"] == "rotation"
    assert 0.0 < seen["flip_mean"] < 0.5
    assert 10.0 < seen["psnr_db"] < 100.0
    # (how far off the content is depends on the M2P, which a loaded box stretches: no fixed bound here)
    assert 0.0 <= seen["holes_pct"] < 80.0
    assert 0.0 <= seen["reg_px_p50"] <= seen["reg_px_p95"]
    assert seen["score_s"] > 0.0  # the time taken is reported (benchmarks/bench_score.py holds the timings)
    assert len(data["seen_frames"]) == seen["samples"]
    assert 'id="seen"' in page.read_text() and 'class="worst"' in page.read_text()

    none = tmp_path / "none.json"
    again = subprocess.run(
        [VVCAST, "score", str(run), "--reprojection", "none", "--out", str(none)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    seen_none = json.loads(none.read_text())["summary"]["seen"]
    assert seen_none["reprojection"] == "none" and seen_none["frames_scored"] == seen["frames_scored"]
    # the rotation puts the content where the true pose's reference has it: the registration must improve; FLIP
    # need not (a reprojected picture is resampled twice and leaves borders, which a slow turn can outweigh), so
    # only its range is checked
    assert seen["reg_px_p50"] < seen_none["reg_px_p50"]
    assert 0.0 < seen_none["flip_mean"] < 0.5
    assert json.loads(run.read_text())["summary"]["seen"] == seen  # --out: the run itself untouched
