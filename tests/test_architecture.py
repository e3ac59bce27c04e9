"""The import rules of docs/architecture.md, as import-linter contracts in pyproject.toml: they hold on the tree, and
a wrong arrow (a copy of the tree with one forbidden import added) breaks them, so the test command would fail."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("predictor", "server", "headset", "assets")


def _lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    """lint-imports over the packages found under ``root``, with the repository's contracts."""
    exe = Path(sys.executable).with_name("lint-imports")
    return subprocess.run(
        [str(exe), "--no-logo", "--no-cache", str(REPO / "pyproject.toml")],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin", "COLUMNS": "400"},
        capture_output=True,
        text=True,
        timeout=120,
    )


def _copy_tree(dst: Path) -> None:
    for name in PACKAGES:
        shutil.copytree(REPO / name, dst / name, ignore=shutil.ignore_patterns("__pycache__", "demo", "*.glb", "*.drc"))


def test_the_tree_keeps_every_contract(tmp_path):
    _copy_tree(tmp_path)
    done = _lint_imports(tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("predictor/evil.py", "import server.protocol\n", "predictor imports nothing of the project"),
        ("headset/evil.py", "import server.session.session\n", "the fake headset is a client"),
        ("server/protocol/evil.py", "import server.render.camera\n", "inside server/, sub-packages import one way"),
        ("server/render/evil.py", "import headset\n", "the server never imports a client"),
    ],
)
def test_a_wrong_arrow_breaks_its_contract(tmp_path, module, line, contract):
    _copy_tree(tmp_path)
    (tmp_path / module).write_text(line)
    done = _lint_imports(tmp_path)
    assert done.returncode != 0
    broken = [ln for ln in done.stdout.splitlines() if ln.endswith("BROKEN")]
    assert any(ln.startswith(contract) for ln in broken), done.stdout
