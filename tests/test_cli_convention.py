"""Every ``vvcast`` command keeps one convention for bad input (server/cli_common.py, docs/server.md): exactly one
``vvcast CMD: error: ...`` line on stderr, exit status 2, no traceback, nothing done first. Each command gets a set
of bad invocations (an unknown option, bad numbers, a missing file, a directory for a file, an empty file, a garbage
file, an output that cannot be written) and hypothesis-made values for its numeric options."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.cli import main

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Files and folders that are wrong as input or as output: each case names one."""
    root = tmp_path_factory.mktemp("bad")
    (root / "empty.csv").write_text("")
    (root / "garbage.csv").write_text("this is not, a trace\n\x00\x01 at all\n")
    (root / "binary.bin").write_bytes(bytes(range(256)) * 8)
    (root / "empty.json").write_text("")
    (root / "garbage.json").write_text("{not json")
    (root / "other.json").write_text('{"frames": 3}')
    (root / "empty.ply").write_text("")
    (root / "garbage.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    (root / "emptydir").mkdir()
    (root / "a_dir").mkdir()
    (root / "a_file").write_text("x")
    (root / "empty.pem").write_text("")
    (root / "garbage.pem").write_text("-----BEGIN CERTIFICATE-----\nnot base64\n-----END CERTIFICATE-----\n")
    return {p.name: p for p in root.iterdir()} | {"missing": root / "missing", "root": root}


def _invoke(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code if isinstance(exc.code, int) else 2
    captured = capsys.readouterr()
    return code, captured.out, captured.err


#: a line of the server's log (vvcast serve logs as it starts; its errors still come as one line of their own)
LOG_LINE = re.compile(r"^\d{4}-\d\d-\d\d [\d:,]+ (INFO|WARNING) ")


def _assert_one_error(command: str, code: int, err: str, argv: list[str]) -> None:
    lines = [line for line in err.strip().splitlines() if command != "serve" or not LOG_LINE.match(line)]
    assert "Traceback" not in err, (argv, err)
    assert code == 2, (argv, code, err)
    # a command with actions names the action too: "vvcast assets import: error: ..."
    errors = [line for line in lines if re.match(rf"vvcast {command}( [a-z]+)?: error: ", line)]
    assert len(errors) == 1, (argv, err)
    others = [line for line in lines if line not in errors]
    assert all("warning" in line.lower() for line in others), (argv, err)


def _cases(bad: dict[str, Path], trace: Path) -> dict[str, list[list[str]]]:
    """command -> bad invocations (argv after the command name)."""
    b = {k: str(v) for k, v in bad.items()}
    out = str(bad["root"] / "out")
    no_dir = str(bad["a_file"] / "sub" / "out.json")  # under a file: it cannot be made
    t = str(trace)
    return {
        "eval": [
            [t, "--out", out, "--bogus"],
            [t, "--out", out, "--step-ms", "0"],
            [t, "--out", out, "--step-ms", "-5"],
            [t, "--out", out, "--step-ms", "nan"],
            [t, "--out", out, "--lat-ms", "0"],
            [t, "--out", out, "--lat", "x"],
            [t, "--out", out, "--samples", "1"],
            [t, "--out", out, "--gap-ms", "inf"],
            [t, "--out", out, "--box-lat", "-60"],
            [t, "--out", out, "--predictor", "nope"],
            [t, "--out", out, "--method", "nope"],
            [t, "--out", out, "--protocol", "sideways"],
            [t],  # --out missing
            [b["missing"], "--out", out],
            [b["emptydir"], "--out", out],
            [b["empty.csv"], "--out", out],
            [b["garbage.csv"], "--out", out],
            [b["binary.bin"], "--out", out],
            [t, "--out", b["a_file"]],
            [t, "--out", b["a_file"] + "/sub"],
        ],
        "replay": [
            [t, "--bogus"],
            [t, "--duration", "0"],
            [t, "--duration", "-1"],
            [t, "--duration", "x"],
            [t, "--fps", "0"],
            [t, "--width", "0"],
            [t, "--height", "1.5"],
            [t, "--start", "-1"],
            [t, "--start", "1e9"],
            [t, "--warmup", "nan"],
            [t, "--lat-ms", "-3"],
            [t, "--eye-size", "3x3"],
            [t, "--views", "3"],
            [t, "--origin", "0", "nan", "0"],
            [t, "--origin", "0", "1"],
            [t, "--url", "ftp://127.0.0.1:1"],
            [b["missing"]],
            [b["a_dir"]],
            [b["empty.csv"]],
            [b["garbage.csv"]],
            [b["binary.bin"]],
            [t, "--json", no_dir],
            [t, "--json", b["a_dir"]],
            [t, "--report", no_dir],
            [t, "--score"],  # needs --json
            [t, "--score", "--json", str(bad["a_file"]) + "/x.json"],
            [t, "--cacert", b["missing"]],
            [t, "--cacert", b["empty.pem"]],
            [t, "--cacert", b["garbage.pem"]],
            [t, "--cacert", b["a_dir"]],
        ],
        "report": [
            [b["missing"], "--out", out + ".html"],
            [b["a_dir"], "--out", out + ".html"],
            [b["empty.json"], "--out", out + ".html"],
            [b["garbage.json"], "--out", out + ".html"],
            [b["other.json"], "--out", out + ".html"],
            [b["binary.bin"], "--out", out + ".html"],
            [b["garbage.json"]],  # --out missing
            [b["garbage.json"], "--out", out + ".html", "--bogus"],
            [b["garbage.json"], "--out", b["a_dir"]],
            [b["garbage.json"], "--out", b["a_file"] + "/x.html"],
            [b["garbage.json"], "--out", out + ".html", "--label", "a", "--label", "b"],
        ],
        "score": [
            [b["missing"]],
            [b["a_dir"]],
            [b["empty.json"]],
            [b["garbage.json"]],
            [b["other.json"]],
            [b["binary.bin"]],
            [b["garbage.json"], "--workers", "-1"],
            [b["garbage.json"], "--workers", "two"],
            [b["garbage.json"], "--reprojection", "sideways"],
            [b["garbage.json"], "--out", b["a_dir"]],
            [b["garbage.json"], "--bogus"],
        ],
        "assets": [
            [],
            ["nope"],
            ["import", b["missing"], "--out", out],
            ["import", b["emptydir"], "--out", out],
            ["import", b["empty.ply"], "--out", out],
            ["import", b["garbage.ply"], "--out", out],
            ["import", b["binary.bin"], "--out", out],
            ["import", b["garbage.ply"]],  # --out missing
            ["import", b["garbage.ply"], "--out", out, "--fps", "0"],
            ["import", b["garbage.ply"], "--out", out, "--fps", "nan"],
            ["import", b["garbage.ply"], "--out", out, "--scale", "-1"],
            ["import", b["garbage.ply"], "--out", out, "--workers", "-2"],
            ["import", b["garbage.ply"], "--out", out, "--frames", "x"],
            ["import", b["garbage.ply"], "--out", out, "--atlas-size", "3x3"],
            ["import", b["garbage.ply"], "--out", out, "--draco-level", "11"],
            ["import", b["garbage.ply"], "--out", out, "--preset", "bogus"],
            ["import", b["garbage.ply"], "--out", out, "--atlas-size", "100000x100000"],
            ["import", b["garbage.ply"], "--out", out, "--point-spacing-mm", "0"],
            ["import", b["garbage.ply"], "--out", out, "--bogus"],
            ["check", "--bogus"],
        ],
    }


COMMANDS = ("eval", "replay", "report", "score", "assets")


@pytest.mark.parametrize("command", COMMANDS)
def test_bad_invocations_give_one_error_line_and_exit_2(
    command: str, bad: dict[str, Path], hololens_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for argv in _cases(bad, hololens_dir / "1.csv")[command]:
        code, out, err = _invoke([command, *argv], capsys)
        _assert_one_error(command, code, err, argv)
        assert "Traceback" not in out, (argv, out)
    assert not (bad["root"] / "out").exists() and not (bad["root"] / "out.html").exists()  # nothing written


def test_unknown_command_and_top_level(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _invoke(["nope"], capsys)
    assert code == 2 and err.startswith("vvcast: error: unknown command 'nope'") and len(err.splitlines()) == 1


def test_serve_bad_invocations(bad: dict[str, Path]) -> None:
    """serve as a subprocess (in-process it would configure logging for the whole test session); a handful of
    cases: its options' own validation is tested in tests/server/web/test_serve_cli.py."""
    b = {k: str(v) for k, v in bad.items()}
    env = {k: v for k, v in os.environ.items() if not k.startswith("VVCAST_")}
    for argv in (
        ["--bogus"],
        ["--port", "70000"],
        ["--port", "x"],
        ["--cert", b["missing"], "--key", b["missing"]],
        ["--asset", b["missing"]],
        ["--asset", b["garbage.ply"]],
    ):
        done = subprocess.run(
            [sys.executable, "-m", "server.cli", "serve", *argv], capture_output=True, text=True, timeout=60, env=env
        )
        _assert_one_error("serve", done.returncode, done.stderr, argv)


# --- hypothesis: any value of a numeric option is either taken or refused in one line, never a traceback ---

#: a value as a user might type it: numbers of every kind, their spellings, and junk
VALUES = st.one_of(
    st.integers(min_value=-(10**12), max_value=10**12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", " ", "1e400", "-0", "0x10", "1_000", "3.", ".5", "nan", "-inf", "1,5", "٣"]),
    st.text(max_size=8),
)


def _numeric(bad: dict[str, Path], trace: Path) -> list[tuple[str, list[str], str]]:
    """(command, argv before the option, option): each run ends in bad input after the option is parsed (a missing
    file), so a value that is taken still ends in one error line, exit 2."""
    missing, out = str(bad["missing"]), str(bad["root"] / "out")
    t = str(trace)
    return [
        *[
            ("eval", [missing, "--out", out], o)
            for o in ("--step-ms", "--samples", "--gap-ms", "--box-lat", "--lat-ms")
        ],
        *[
            ("replay", [missing], o)
            for o in ("--duration", "--start", "--fps", "--width", "--height", "--lat-ms", "--warmup", "--score-every")
        ],
        ("replay", [t, "--json", str(bad["a_file"] / "x.json")], "--late-drop-ms"),
        ("score", [missing], "--workers"),
        *[
            ("assets", ["import", missing, "--out", out], o)
            for o in ("--fps", "--scale", "--workers", "--crf", "--uv-bits", "--position-bits", "--point-spacing-mm")
        ],
    ]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_numeric_option_values(data: st.DataObject, bad: dict[str, Path], hololens_dir: Path, capsys) -> None:
    command, argv, option = data.draw(st.sampled_from(_numeric(bad, hololens_dir / "1.csv")))
    value = data.draw(VALUES)
    full = [command, *argv, f"{option}={value}"]  # "=": a value that starts with '-' is not taken for an option
    code, _, err = _invoke(full, capsys)
    _assert_one_error(command, code, err, full)


def test_progress_bar_only_on_a_terminal_and_after_the_first_report() -> None:
    """server.cli_common.progress_bar draws nothing until the first report, and nothing at all when disabled."""
    from server.cli_common import progress_bar

    with progress_bar("x", "frame", enabled=False) as report:
        report(1, 3)
    with progress_bar("x", "frame", enabled=True) as report:
        assert report._bar is None  # created at the first report, after the caller's checks
        report(2, 4)
        assert report._bar is not None and report._bar.n == 2 and report._bar.total == 4


def test_status_line_text() -> None:
    from headset.status import LiveStatus, format_status

    assert format_status(LiveStatus(5.0, None, 0, None, 0, False), None, 30.0) == "replay: connecting..."
    line = format_status(LiveStatus(13_000.0, 1_000.0, 300, 44.4, 1, True), 29.84, 30.0)
    assert line == "replay 12.0/30 s  29.8 fps  M2P 44 ms  1 reconnect"
    assert format_status(LiveStatus(2_000.0, 1_000.0, 3, None, 0, False), None, None).endswith("(no session)")


def test_eval_old_option_names_still_work_with_a_warning(
    hololens_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--method and --lat are kept for one release: the same results as --predictor and --lat-ms, and one warning
    each that names the new option."""
    common = ["eval", str(hololens_dir / "1.csv"), "--no-figures", "--quiet", "--samples", "2001"]
    assert main([*common, "--predictor", "cv", "--lat-ms", "60", "--out", str(tmp_path / "new")]) == 0
    assert capsys.readouterr().err == ""
    assert main([*common, "--method", "cv", "--lat", "60", "--out", str(tmp_path / "old")]) == 0
    warnings = capsys.readouterr().err.strip().splitlines()
    assert warnings == [
        "vvcast eval: warning: --method is now --predictor (the old name goes in the next release)",
        "vvcast eval: warning: --lat is now --lat-ms (the old name goes in the next release)",
    ]
    assert (tmp_path / "old" / "summary.csv").read_text() == (tmp_path / "new" / "summary.csv").read_text()
