"""Atomic file replacement: a reader that has a file open keeps the old contents while it is rebuilt."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def replace_with(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` to create a temporary sibling of ``path`` (same suffix), then rename it over ``path``."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes(path: Path, data: bytes) -> None:
    replace_with(path, lambda tmp: tmp.write_bytes(data))
