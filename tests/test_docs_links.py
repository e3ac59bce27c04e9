"""Every relative link in the README, CONTRIBUTING.md and docs/ points at a file of the repository (and, with a
#fragment, at a heading of it), and every `docs/NAME.md` named in a comment of the compose files, the Dockerfile or
pyproject.toml exists: a newcomer who follows one never lands on nothing."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGES = sorted([REPO / "README.md", REPO / "CONTRIBUTING.md", *(REPO / "docs").glob("*.md")])
MENTIONS = sorted([*REPO.glob("compose*.yaml"), REPO / "pyproject.toml", REPO / "docker" / "Dockerfile"])
LINK = re.compile(r"\]\(([^)\s]+)\)")
DOC_NAME = re.compile(r"\bdocs/[\w.-]+\.md\b")


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation dropped, spaces to '-'."""
    out = set()
    for line in page.read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"\s", "-", re.sub(r"[^\w\s-]", "", title)))
    return out


def _broken_links(page: Path, root: Path = REPO) -> list[str]:
    broken = []
    for number, line in enumerate(page.read_text().splitlines(), 1):
        for target in LINK.findall(line):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            path, _, fragment = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.relative_to(root)}:{number}: {target} (no such file)")
            elif fragment and dest.suffix == ".md" and fragment not in _anchors(dest):
                broken.append(f"{page.relative_to(root)}:{number}: {target} (no such heading)")
    return broken


@pytest.mark.parametrize("page", [p for p in PAGES if p.exists()], ids=lambda p: str(p.relative_to(REPO)))
def test_every_link_of_a_page_resolves(page):
    assert _broken_links(page) == []


@pytest.mark.parametrize("path", [p for p in MENTIONS if p.exists()], ids=lambda p: str(p.relative_to(REPO)))
def test_every_doc_named_in_a_config_file_exists(path):
    missing = [name for name in DOC_NAME.findall(path.read_text()) if not (REPO / name).exists()]
    assert missing == []


def test_the_checker_finds_a_broken_link_and_a_missing_heading(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# A heading, here\n")
    page.write_text("[ok](other.md#a-heading-here) [gone](nowhere.md) [bad](other.md#nothing)\n")
    assert _broken_links(page, root=tmp_path) == [
        "page.md:1: nowhere.md (no such file)",
        "page.md:1: other.md#nothing (no such heading)",
    ]
