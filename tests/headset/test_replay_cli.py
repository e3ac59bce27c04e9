"""`vvcast replay` on the command line: bad input or an unreachable server give one clear line, exit code."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from server.cli import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


def test_bad_trace_file_names_file_and_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("timestamp,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n166000,0,0,zero,0,0,0,1\n")
    assert main(["replay", str(bad), "--url", f"http://127.0.0.1:{_free_port()}"]) == 2
    err = _one_line_error(capsys)
    assert "bad.csv:3" in err and "'z'" in err


def test_missing_trace_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv" in _one_line_error(capsys)


def test_start_past_the_end_of_the_trace(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(hololens_dir / "1.csv"), "--start", "1000"]) == 2
    assert "no trace samples from 1000" in _one_line_error(capsys)


def test_bad_url(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(hololens_dir / "1.csv"), "--url", "ftp://127.0.0.1:1"]) == 2
    assert "ftp://127.0.0.1:1" in _one_line_error(capsys)


def test_server_unreachable(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    code = main(["replay", str(hololens_dir / "1.csv"), "--url", f"http://127.0.0.1:{port}", "--duration", "1"])
    assert code == 3
    err = _one_line_error(capsys)
    assert f"127.0.0.1:{port}" in err and "cannot reach the server" in err


def test_bad_duration_is_an_argument_error(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(hololens_dir / "1.csv"), "--duration", "-3"])
    assert exc.value.code == 2
    assert "argument --duration: must be > 0" in capsys.readouterr().err


def test_scale_out_of_range_is_an_argument_error(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(hololens_dir / "1.csv"), "--scale", "0.05"])
    assert exc.value.code == 2
    assert "argument --scale: 0.05 is not in 0.1..1" in capsys.readouterr().err


def test_scale_goes_into_the_hello(hololens_dir: Path) -> None:
    """--scale is hello.scale, as the server reads it: with --no-adapt the size streamed (the seen-picture grid's
    fixed settings)."""
    import argparse

    from headset.cli import _config, configure
    from headset.client import ReplaySession
    from predictor.traces.loader import load_trace
    from predictor.traces.sampling import interpolate
    from server.protocol import client_messages

    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args(["t.csv", "--views", "2", "--eye-size", "1440x936", "--scale", "0.25", "--no-adapt"])
    trace = load_trace(hololens_dir / "1.csv")
    session = ReplaySession(trace, _config(args, None), lambda t_s: interpolate(trace, t_s))
    hello = client_messages.parse_client_message(json.dumps(session._hello().to_json()))
    assert (hello.scale, hello.adapt, hello.width, hello.height) == (0.25, False, 2880, 936)


def test_loop_needs_a_duration(hololens_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(hololens_dir / "1.csv"), "--loop", "--url", f"http://127.0.0.1:{_free_port()}"]) == 2
    assert "--loop needs --duration" in _one_line_error(capsys)
