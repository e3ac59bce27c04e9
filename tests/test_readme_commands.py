"""The README's headline table is what the README's commands print: the two `vvcast eval` commands under it are read
from the README, run on the recordings in ../shared, and their summary.csv compared with the table's cells."""

from __future__ import annotations

import csv
import re
import shlex
from pathlib import Path

import pytest

from server.cli import main

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
#: the table's row label -> the folder of ../shared/traces its command reads
HEADSETS = {"HoloLens": "hololens", "Meta Quest Pro": "eyenavgs"}

pytestmark = pytest.mark.slow


def _headline_section() -> str:
    text = README.read_text()
    section = text[text.index("## Headline") + 1 :]
    return section[: section.index("\n## ")]


def _headline_commands() -> dict[str, list[str]]:
    """The README's `vvcast eval` commands under the headline table, by the traces folder they read."""
    section = _headline_section()
    commands = {}
    for line in section.splitlines():
        line = line.strip()
        if line.startswith(".venv/bin/vvcast eval "):
            argv = shlex.split(line)[1:]
            folder = Path(argv[1]).name
            commands[folder] = argv
    return commands


def _headline_table() -> dict[str, dict[str, tuple[float, float]]]:
    """{traces folder: {method: (angle deg, position mm)}} from the README's headline table."""
    section = _headline_section()
    # the predictors' table: the one whose header starts with "| headset |" (the section has others)
    lines = section.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| headset |"))
    rows = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        rows.append(ln)
    methods = [cell.strip(" `") for cell in rows[0].strip("|").split("|")[1:]]
    table = {}
    for row in rows[2:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        label = re.sub(r"\s*\(.*\)$", "", cells[0])
        values = {}
        for method, cell in zip(methods, cells[1:], strict=True):
            angle, position = (float(v) for v in cell.split("/"))
            values[method] = (angle, position)
        table[HEADSETS[label]] = values
    return table


def test_the_readme_names_a_command_for_each_row():
    assert set(_headline_commands()) == set(_headline_table()) == set(HEADSETS.values())


@pytest.mark.parametrize("folder", sorted(HEADSETS.values()))
def test_the_headline_commands_print_the_headline_table(folder, tmp_path, hololens_dir, eyenavgs_dir):
    traces = {"hololens": hololens_dir, "eyenavgs": eyenavgs_dir}[folder]
    argv = _headline_commands()[folder]
    argv[1] = str(traces)
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    assert main([*argv, "--quiet"]) == 0
    with (tmp_path / "out" / "summary.csv").open() as f:
        summary = {row["method"]: row for row in csv.DictReader(f)}
    for method, (angle_deg, position_mm) in _headline_table()[folder].items():
        row = summary[method]
        assert round(float(row["mae_ang_deg"]), 3) == angle_deg, (method, row["mae_ang_deg"])
        assert round(float(row["mae_pos_m"]) * 1000.0, 2) == position_mm, (method, row["mae_pos_m"])
