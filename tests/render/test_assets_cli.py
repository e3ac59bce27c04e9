"""``vvcast assets build|check`` through the real CLI entry point."""

from __future__ import annotations

from pathlib import Path

from server.cli import main


def test_build_then_check(tmp_path: Path, capsys) -> None:
    assert main(["assets", "build", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "wave.json").is_file() and (tmp_path / "figure.glb").is_file()
    assert main(["assets", "check", "--dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "volumetric, 60 frames at 30 fps" in out and out.count("ok ") == 3


def test_check_reports_a_bad_file(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "broken.drc"
    bad.write_bytes(b"\x00" * 10)
    (tmp_path / "broken.png").write_bytes(b"")
    assert main(["assets", "check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "broken" in out and "Traceback" not in out
