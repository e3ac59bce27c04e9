"""The timed tests' recorder (tests/timed_bounds.py) and the margins table (scripts/timed_margins.py) on a
hand-written log: which run is the worst, the margin's arithmetic for both kinds of bound, the flag under 2x, and one
error line for a bad log."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from timed_bounds import LOG_ENV, record_bound

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "timed_margins.py"
_spec = importlib.util.spec_from_file_location("timed_margins", SCRIPT)
assert _spec and _spec.loader
tm = importlib.util.module_from_spec(_spec)
sys.modules["timed_margins"] = tm  # dataclasses look their module up while the class is made
_spec.loader.exec_module(tm)


def _line(test: str, name: str, measured: float | None, bound: float, kind: str) -> str:
    return json.dumps({"test": test, "name": name, "measured": measured, "bound": bound, "kind": kind, "t_s": 0.0})


RUN_1 = [
    _line("t.py::restart", "first_frame_s", 3.0, 9.0, "max"),
    _line("t.py::restart", "attempt_s", 0.5, 1.5, "max"),
    _line("t.py::e2e", "fps", 29.0, 25.0, "min"),
    _line("t.py::track", "elapsed_s", 1.10, 1.14, "max"),  # bound 1.1 + 0.04 x 1 late tick
    _line("t.py::net", "resume_ms", None, 2000.0, "max"),
]
RUN_2 = [
    _line("t.py::restart", "first_frame_s", 4.5, 9.0, "max"),  # the slowest: 9 / 4.5 = 2.0x, not flagged
    _line("t.py::restart", "attempt_s", 0.6, 1.5, "max"),  # 2.5x
    _line("t.py::e2e", "fps", 27.5, 25.0, "min"),  # the lowest rate: 27.5 / 25 = 1.1x, flagged
    _line("t.py::track", "elapsed_s", 1.20, 1.26, "max"),  # 4 late: slower, yet 1.05x against 1.14 / 1.10 = 1.036x
    _line("t.py::net", "resume_ms", 400.0, 2000.0, "max"),
]


@pytest.fixture()
def logs(tmp_path: Path) -> list[Path]:
    one, two = tmp_path / "run1.jsonl", tmp_path / "run2.jsonl"
    one.write_text("\n".join(RUN_1) + "\n")
    two.write_text("\n".join(RUN_2) + "\n\n")  # a blank line is allowed
    return [one, two]


def test_worst_run_and_margin_for_both_kinds(logs: list[Path]) -> None:
    rows = {(r.test, r.name): r for r in tm.rows(tm.read_logs(logs))}
    assert list(rows) == [
        ("t.py::restart", "first_frame_s"),
        ("t.py::restart", "attempt_s"),
        ("t.py::e2e", "fps"),
        ("t.py::track", "elapsed_s"),
        ("t.py::net", "resume_ms"),
    ]
    first = rows["t.py::restart", "first_frame_s"]
    assert (first.runs, first.worst.measured, first.margin, first.flagged) == (2, 4.5, 2.0, False)
    assert rows["t.py::restart", "attempt_s"].margin == pytest.approx(2.5)
    fps = rows["t.py::e2e", "fps"]
    assert fps.worst.measured == 27.5 and fps.margin == pytest.approx(1.1) and fps.flagged
    track = rows["t.py::track", "elapsed_s"]  # each run against its own bound: the faster run is the worse one
    assert track.worst.measured == 1.10 and track.margin == pytest.approx(1.14 / 1.10) and track.bounds == (1.14, 1.26)
    never = rows["t.py::net", "resume_ms"]
    assert never.worst.measured is None and never.margin == 0.0 and never.flagged


def test_margin_edges() -> None:
    assert tm.Record("t", "gap_ms", 0.0, 500.0, "max").margin() == math.inf  # no gap at all
    assert tm.Record("t", "frames", 0.0, 40.0, "min").margin() == 0.0
    assert tm.Record("t", "fps", 30.0, 15.0, "min").margin() == 2.0
    assert tm.Record("t", "late", 3.0, 0.0, "min").margin() == math.inf  # a lower bound of 0 cannot be missed
    assert tm.Record("t", "exit_s", 12.0, 10.0, "max").margin() == pytest.approx(10 / 12)  # failed: < 1


def test_table_flags_and_prints_the_worst(logs: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert tm.main([str(p) for p in logs]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("| test | measure | bound | runs | worst | margin |")
    by_measure = {line.split(" | ")[1]: line for line in out[2:7]}
    assert by_measure["first_frame_s"] == "| t.py::restart | first_frame_s | <= 9 | 2 | 4.5 | 2.00x |  |"
    assert by_measure["fps"] == "| t.py::e2e | fps | >= 25 | 2 | 27.5 | 1.10x | **yes** |"
    assert by_measure["elapsed_s"].startswith("| t.py::track | elapsed_s | <= 1.14..1.26 (this run 1.14) | 2 | 1.1 |")
    assert by_measure["resume_ms"] == "| t.py::net | resume_ms | <= 2000 | 2 | never | 0.00x | **FAILED** |"
    assert out[-1] == "5 measures, 3 with a margin under 2x"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json\n", "run.jsonl:1: not JSON"),
        ('{"test": "t", "name": "n", "measured": 1, "bound": 2}\n', "run.jsonl:1: no kind"),
        ('{"test": "t", "name": "n", "measured": 1, "bound": 2, "kind": "less"}\n', "kind must be max or min"),
        ('{"test": "t", "name": "n", "measured": "fast", "bound": 2, "kind": "max"}\n', "must be numbers"),
        ("\n", "no records in"),
    ],
)
def test_a_bad_log_is_one_error_line(tmp_path: Path, text: str, message: str) -> None:
    log = tmp_path / "run.jsonl"
    log.write_text(text)
    done = subprocess.run([sys.executable, str(SCRIPT), str(log)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stdout == "", done
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("timed_margins: error: ") and message in lines[0], done.stderr


def test_a_missing_log_is_one_error_line(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "none.jsonl")], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "cannot be read" in done.stderr, done.stderr


def test_record_bound_appends_a_line_only_when_asked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest
) -> None:
    log = tmp_path / "timed.jsonl"
    monkeypatch.delenv(LOG_ENV, raising=False)
    record_bound(request.node.nodeid, "elapsed_s", 0.5, 1.0, "max")
    assert not log.exists()
    monkeypatch.setenv(LOG_ENV, str(log))
    record_bound(request.node.nodeid, "elapsed_s", 0.5, 1.0, "max")
    record_bound(request.node.nodeid, "resume_ms", None, 2000, "max")
    record_bound(request.node.nodeid, "fps", float("nan"), 25, "min")
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(d["name"], d["measured"], d["bound"], d["kind"]) for d in lines] == [
        ("elapsed_s", 0.5, 1.0, "max"),
        ("resume_ms", None, 2000.0, "max"),
        ("fps", None, 25.0, "min"),
    ]
    assert lines[0]["test"] == request.node.nodeid == "tests/test_timed_margins.py::" + request.node.name
    with pytest.raises(ValueError, match="kind must be one of"):
        record_bound(request.node.nodeid, "fps", 30, 25, "at least")  # type: ignore[arg-type]
    monkeypatch.setenv(LOG_ENV, str(tmp_path / "no" / "such" / "dir.jsonl"))
    record_bound(request.node.nodeid, "elapsed_s", 0.5, 1.0, "max")  # cannot be written: the test goes on
    assert tm.rows(tm.read_logs([log]))[0].margin == 2.0  # what record_bound writes, the script reads
