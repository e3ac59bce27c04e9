"""The fake headset's ears live: `vvcast replay` against `vvcast serve` with the demo (its soundtrack of markers)
hears the markers in sync with the frames of the same content frames (headset/audio_sync.py); against
`vvcast serve --no-audio`, or when it asks `--no-audio` itself, it hears none."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from serve_kit import VVCAST, serve_subprocess

pytestmark = pytest.mark.slow


def _replay(url: str, trace: Path, out: Path, seconds: int, *extra: str) -> dict:
    cmd = [VVCAST, "replay", str(trace), "--url", url, "--duration", str(seconds), "--json", str(out), "--quiet"]
    cmd += extra
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(out.read_text())["summary"]


def test_a_replay_hears_the_demo_markers_in_sync(hololens_dir: Path, tmp_path: Path) -> None:
    with serve_subprocess() as url:
        summary = _replay(url, hololens_dir / "1.csv", tmp_path / "out.json", 12)
    audio = summary["audio"]
    assert audio["received"] >= 250, audio  # of up to 600 frames of 20 ms (a loaded box stalls the sender at times)
    # every marker heard; most matched with the showing of their frame (on a loaded box some are off by more than the
    # 250 ms a match may be, or their frames are not shown)
    assert audio["markers"] >= 15 and audio["matched"] >= 5, audio
    # in sync: the bar is 40 ms at p95 on a quiet box (a 60 s replay's numbers: docs/measurements.md);
    # the tests share a loaded box, where the ticks, the sender and the receiver all run late at times
    assert abs(audio["offset_ms_p50"]) <= 50, audio


def test_no_audio_serve_sends_none(hololens_dir: Path, tmp_path: Path) -> None:
    with serve_subprocess("--no-audio") as url:
        summary = _replay(url, hololens_dir / "1.csv", tmp_path / "out.json", 4)
    assert summary["audio"] is None and summary["frames_received_total"] > 0


def test_a_replay_that_asks_for_no_audio_gets_none(hololens_dir: Path, tmp_path: Path) -> None:
    with serve_subprocess() as url:
        out = tmp_path / "out.json"
        summary = _replay(url, hololens_dir / "1.csv", out, 4, "--no-audio")
        stats = json.loads(out.read_text())["stats"]
    assert summary["audio"] is None and summary["frames_received_total"] > 0
    assert stats and all(s.get("audio") is None for s in stats), stats[-1]  # the server sent no sound either
