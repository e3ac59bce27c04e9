"""`vvcast eval` end to end: output files and columns, and one clear line with exit status 2 for bad input."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest
from bad_trace_cases import BAD_FILES

from server.cli import main

RESULT_COLUMNS = (
    "method,trace,lat_ms,mae_pos_m,mae_ang_deg,rmse_pos_m,rmse_ang_deg,p99_ang_deg,max_ang_deg,n_gt10,n_gt45"
)


def test_writes_results_and_summary(hololens_dir, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "eval",
            str(hololens_dir / "5.csv"),
            str(hololens_dir / "6.csv"),
            "--predictor",
            "baseline",
            "kalman-paper",
            "--lat-ms",
            "20",
            "60",
            "--out",
            str(out),
            "--no-figures",
        ]
    )
    assert rc == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0] == RESULT_COLUMNS
    assert len(lines) == 1 + 2 * 2 * 2
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [(r["method"], r["lat_ms"], r["n_traces"]) for r in rows] == [
        ("baseline", "20", "2"),
        ("baseline", "60", "2"),
        ("kalman-paper", "20", "2"),
        ("kalman-paper", "60", "2"),
    ]
    per_trace = [r for r in csv.DictReader((out / "results.csv").open()) if r["method"] == "baseline"]
    mean = (float(per_trace[0]["mae_ang_deg"]) + float(per_trace[2]["mae_ang_deg"])) / 2
    assert float(rows[0]["mae_ang_deg"]) == pytest.approx(mean)
    assert "kalman-paper" in capsys.readouterr().out


def test_online_protocol_writes_skipped_counts(hololens_dir, tmp_path):
    out = tmp_path / "online"
    rc = main(
        [
            "eval",
            str(hololens_dir / "8.csv"),
            "--predictor",
            "baseline",
            "--lat-ms",
            "60",
            "--protocol",
            "online",
            "--out",
            str(out),
            "--no-figures",
            "--quiet",
        ]
    )
    assert rc == 0
    (row,) = csv.DictReader((out / "online_skipped.csv").open())
    assert int(row["n_skipped_gap"]) > 0  # trace 8 has a 603 ms gap
    assert (out / "results.csv").read_text().splitlines()[0] == RESULT_COLUMNS


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_exit_2_one_line(tmp_path, capsys, case):
    lines, line, _ = BAD_FILES[case]
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    rc = main(["eval", str(path), "--predictor", "baseline", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1, err
    where = f"{path}:{line}:" if line is not None else f"{path}:"
    assert err[0].startswith(f"vvcast eval: error: {where}")
    assert not (tmp_path / "o").exists()


def test_short_last_line_is_a_warning_not_an_error(hololens_dir, tmp_path, capsys):
    text = (hololens_dir / "1.csv").read_text().splitlines()
    path = tmp_path / "cut.csv"
    path.write_text("\n".join(text + ["637231070262400000, 2.7"]) + "\n")
    rc = main(
        [
            "eval",
            str(path),
            "--predictor",
            "baseline",
            "--lat-ms",
            "20",
            "--out",
            str(tmp_path / "o"),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert f"vvcast eval: warning: {path}:{len(text) + 1}: dropped a short last line" in err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--predictor", "nosuch"], "unknown method nosuch"),
        (["--lat-ms", "22"], "not positive whole multiples of the 5 ms step"),
    ],
)
def test_bad_options(hololens_dir, tmp_path, capsys, args, message):
    rc = main(["eval", str(hololens_dir / "1.csv"), "--out", str(tmp_path / "o"), "--quiet", *args])
    assert rc == 2
    assert message in capsys.readouterr().err


def test_missing_path(tmp_path, capsys):
    rc = main(["eval", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "no such file or directory" in capsys.readouterr().err


def test_real_entry_point_no_traceback(tmp_path, repo_root):
    path = tmp_path / "bad.csv"
    path.write_text("timestamp,x,y,z,qx,qy,qz,qw\n1,0,0,0,0,0,0,1\n2,0,0,zz,0,0,0,1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "server.cli", "eval", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=repo_root,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"vvcast eval: error: {path}:3: column 'z': expected a finite number, found 'zz'"
