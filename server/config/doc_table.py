"""docs/server.md's table of ``vvcast serve`` options, made from the option specs.

    python -m server.config.doc_table            # print the table
    python -m server.config.doc_table --write    # replace it in docs/server.md (between the two markers)

tests/server/web/test_config.py fails when the doc's table differs from this one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from server.config.argv import default_text
from server.config.server_config import field_types, specs
from server.config.values import FALSE_WORDS, TRUE_WORDS, optional
from server.protocol.ice_server import IceServer

BEGIN = "<!-- options table: made by `python -m server.config.doc_table --write`; edit server/config/, not here -->"
END = "<!-- end of the options table -->"
DOC = Path(__file__).resolve().parents[2] / "docs" / "server.md"


def _kind_text(kind: Any) -> str:
    kind, can_be_none = optional(kind)
    text = {
        bool: f"{'/'.join(TRUE_WORDS)} or {'/'.join(FALSE_WORDS)}",
        int: "integer",
        float: "number",
        str: "text",
        Path: "path",
        tuple[str, ...]: "list",
        tuple[IceServer, ...]: "list",
    }.get(kind, str(kind))
    return text


def _row(name: str) -> str:
    spec = specs()[name]
    kind = field_types()[name]
    base, _ = optional(kind)
    if spec.flag is None:
        flags = "(environment only)"
    elif base is bool and spec.parse is None:
        flags = f"`{spec.flag}`, `--no-{spec.flag.removeprefix('--')}`"
    else:
        flags = f"`{spec.flag}{' ' + spec.metavar if spec.metavar else ''}`" + (" (repeat)" if spec.repeat else "")
    env = f"`{spec.env}`" + "".join(f" (old: `{alias}`)" for alias in spec.env_aliases)
    if spec.choices:
        accepted = ", ".join(f"`{c}`" for c in spec.choices)
    else:
        accepted = _kind_text(kind) + (f", {spec.check.text}" if spec.check is not None else "")
    meaning = spec.help + (f". {spec.more}" if spec.more else "")
    default = f"`{default_text(name)}`" if spec.default_text is None else spec.default_text
    return f"| {flags} | {env} | {default} | {accepted} | {meaning} |"


def table() -> str:
    """The markdown table, between its two markers."""
    rows = [_row(name) for name in specs()]
    head = ["| option | environment | default | accepted | meaning |", "|---|---|---|---|---|"]
    return "\n".join([BEGIN, *head, *rows, END])


def in_doc(text: str) -> str | None:
    """The table as docs/server.md has it (markers included), or None when the markers are missing."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        return None
    return text[start : end + len(END)]


def write(path: Path = DOC) -> bool:
    """Replace the table in ``path``; False when it was already up to date."""
    text = path.read_text()
    old = in_doc(text)
    if old is None:
        raise SystemExit(f"{path}: no options table markers ({BEGIN!r} ... {END!r})")
    new = table()
    if old == new:
        return False
    path.write_text(text.replace(old, new))
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m server.config.doc_table", description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"replace the table in {DOC}")
    args = parser.parse_args(argv)
    if args.write:
        print(f"{DOC}: {'table rewritten' if write() else 'up to date'}")
    else:
        print(table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
