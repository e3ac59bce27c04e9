"""The CI skip rule (tests/needs.py, enforced by tests/conftest.py): under ``CI=true`` a skip for a reason outside
ALLOWED_SKIPS fails and says why, an allowed one stays a skip, and outside CI every skip stays; no test in the
tree skips by any other route than tests/needs.py or an allowed reason."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest
from needs import ALLOWED_SKIPS, allowed_skip, skip_because

TESTS = Path(__file__).resolve().parent

CASES = """
import pytest
from needs import require, skip_because


def test_missing_tool():
    require(None, "the command frobnicate")


def test_plain_skip():
    pytest.skip("something is not installed")


def test_allowed_skip():
    skip_because("no NVIDIA GPU", "NVENC needs one")


@pytest.mark.skipif(True, reason="not Linux: a marker's reason")
def test_allowed_marker():
    pass


@pytest.mark.skipif(True, reason="openssl is not installed here")
def test_disallowed_marker():
    pass


def test_passes():
    assert True
"""


def _run(tmp_path: Path, ci: str | None) -> dict[str, str]:
    """Run CASES with tests/conftest.py as a plugin; each test's outcome and the run's output."""
    (tmp_path / "test_cases.py").write_text(CASES)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "conftest", "-p", "no:cacheprovider", "-rA", "-v", "test_cases.py"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    outcomes: dict[str, str] = {}
    for line in proc.stdout.splitlines():  # -v: "test_cases.py::test_x OUTCOME ..."
        if line.startswith("test_cases.py::") and len(line.split()) > 1:
            name, outcome = line.split()[:2]
            outcomes[name.split("::")[1]] = outcome
    outcomes["_output"] = proc.stdout + proc.stderr
    return outcomes


def test_under_ci_only_allowed_skips_stay_skips(tmp_path: Path) -> None:
    out = _run(tmp_path, "true")
    assert out.get("test_missing_tool") == "FAILED", out["_output"]
    assert "CI: the command frobnicate is missing" in out["_output"]
    assert out.get("test_plain_skip") == "FAILED", out["_output"]
    assert "CI allows no skip for this reason: something is not installed" in out["_output"]
    assert out.get("test_disallowed_marker") in ("FAILED", "ERROR"), out["_output"]  # a marker fails in setup
    assert out.get("test_allowed_skip") == "SKIPPED", out["_output"]
    assert out.get("test_allowed_marker") == "SKIPPED", out["_output"]
    assert out.get("test_passes") == "PASSED", out["_output"]


def test_outside_ci_every_skip_stays_a_skip_with_its_reason(tmp_path: Path) -> None:
    out = _run(tmp_path, None)
    for name in ("test_missing_tool", "test_plain_skip", "test_disallowed_marker", "test_allowed_skip"):
        assert out.get(name) == "SKIPPED", (name, out["_output"])
    assert "the command frobnicate is missing (scripts/install.sh provides it)" in out["_output"]
    assert out.get("test_passes") == "PASSED", out["_output"]


def test_allowed_reasons_are_the_documented_few() -> None:
    assert set(ALLOWED_SKIPS) == {"no NVIDIA GPU", "an NVIDIA GPU", "not root", "not Linux", "no IPv6"}
    assert allowed_skip("Skipped: not root: ip netns needs CAP_SYS_ADMIN")
    assert not allowed_skip("Skipped: haproxy is not installed")
    assert not allowed_skip("not rooted: a reason that only looks like one")
    with pytest.raises(ValueError, match="not one of"):
        skip_because("no Docker", "a kind that is not allowed")


def _literal_text(node: ast.expr | None) -> str | None:
    """The text of a str or the literal start of an f-string (None: not known before run time)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr) and node.values and isinstance(node.values[0], ast.Constant):
        return str(node.values[0].value)
    return None


def test_no_test_skips_around_the_rule() -> None:
    """pytest.skip, skipif and importorskip appear only in tests/needs.py or with an allowed reason, so a skip for
    something the install provides goes through ``needs.require`` (which fails under CI)."""
    offenders = []
    for path in sorted(TESTS.rglob("*.py")):
        if path.name == "needs.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.Call):
                continue
            name = ast.unparse(node.func)
            if name.endswith("importorskip"):
                offenders.append(f"{path.relative_to(TESTS)}:{node.lineno} importorskip")
            elif name in ("pytest.skip", "pytest.mark.skipif"):
                reason = next((k.value for k in node.keywords if k.arg == "reason"), None)
                if name == "pytest.skip" and node.args:
                    reason = node.args[0]
                text = _literal_text(reason)
                if text is None or not allowed_skip(text):
                    offenders.append(f"{path.relative_to(TESTS)}:{node.lineno} {name}({ast.unparse(reason or node)})")
    assert not offenders, "skips outside tests/needs.py's rule:\n" + "\n".join(offenders)
