"""benchmarks/sessions_per_gpu.py: which K held (every session >= 29 fps and M2P p95 <= 100 ms), and its path on a
box without a GPU, run as the lent machine would run it (``python benchmarks/gpu_check.py --sessions-per-gpu``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.sessions_per_gpu import Step, held_most, judge
from server.web.box.gpus import find_gpus

REPO = Path(__file__).resolve().parents[2]


def _s(fps: float, p95: float) -> dict:
    return {"fps": fps, "m2p_ms": {"p95": p95}}


def test_a_k_holds_only_when_every_session_does() -> None:
    assert judge(2, [_s(30.0, 60.0), _s(29.0, 100.0)]) == Step(2, 29.0, 100.0, True)
    assert not judge(2, [_s(30.0, 60.0), _s(28.9, 50.0)]).held
    assert not judge(2, [_s(30.0, 60.0), _s(30.0, 101.0)]).held
    assert not judge(2, [_s(30.0, 60.0), {"failed": "exit 1"}]).held
    assert not judge(2, [_s(30.0, 60.0)]).held  # a session missing
    assert not judge(1, [{"fps": 30.0, "m2p_ms": None}]).held


def test_the_most_held_is_the_last_of_the_first_run_that_held() -> None:
    steps = [Step(1, 30, 40, True), Step(2, 30, 60, True), Step(3, 27, 150, False)]
    assert held_most(steps) == 2
    assert held_most([Step(1, 20, 300, False)]) == 0
    assert held_most([]) == 0


@pytest.mark.skipif(bool(find_gpus()), reason="an NVIDIA GPU: the no-GPU path cannot be observed where one is")
def test_without_a_gpu_it_says_not_measured() -> None:
    out = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "gpu_check.py"), "--sessions-per-gpu", "--duration", "5"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "sessions per GPU: not measured: no GPU" in out.stdout
