"""What every ``vvcast`` command shares (docs/cli.md).

- Errors go to stderr as one line ``vvcast CMD: error: ...``; exit status 2 for bad usage or bad input (raise
  :class:`UsageError`), 1 for a failure while running (raise :class:`RunFailure`); server/cli.py's dispatcher
  prints both. User input never ends in a traceback.
- Progress bars (tqdm) only when stderr is a terminal, not with ``--quiet``, and only once the input is checked
  (:func:`progress_bar` creates its bar at the first report, which the callers make after their checks).
- Output paths are checked before the work starts (:func:`check_output_file`, :func:`check_output_dir`).

predictor/ may not import this (it imports nothing of the project): ``vvcast eval`` keeps a tiny equivalent of the
same rules in predictor/evaluation/cli.py.
"""

from __future__ import annotations

import argparse
import math
import os
import ssl
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


class UsageError(Exception):
    """Bad usage or bad input (a missing file, a value out of range): one line on stderr, exit status 2."""

    exit_code = 2


class RunFailure(Exception):
    """A failure while running (the input was good): one line on stderr, exit status ``exit_code`` (default 1)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def print_error(prog: str, message: object) -> None:
    """``PROG: error: MESSAGE`` on stderr (``prog`` as ``vvcast CMD``)."""
    print(f"{prog}: error: {message}", file=sys.stderr)


def print_warning(prog: str, message: object) -> None:
    """``PROG: warning: MESSAGE`` on stderr."""
    print(f"{prog}: warning: {message}", file=sys.stderr)


def number(kind: type[int] | type[float], minimum: float | None = None, *, above: bool = False) -> Callable[[str], Any]:
    """An argparse ``type=`` for a finite number of ``kind``, at least ``minimum`` (greater than it with ``above``).

    argparse names the option in its message: ``vvcast replay: error: argument --fps: must be > 0, got '0'``.
    """

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be {'an integer' if kind is int else 'a number'}, got {text!r}"
            ) from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if minimum is not None and (value <= minimum if above else value < minimum):
            raise argparse.ArgumentTypeError(f"must be {'>' if above else '>='} {minimum:g}, got {text!r}")
        return value

    parse.__name__ = kind.__name__  # argparse's "invalid int value" fallback names the type
    return parse


positive_float = number(float, 0, above=True)
positive_int = number(int, 0, above=True)
non_negative_float = number(float, 0)
non_negative_int = number(int, 0)


def add_quiet(parser: argparse.ArgumentParser, what: str = "no progress or summary on the terminal") -> None:
    """The ``--quiet`` every command has."""
    parser.add_argument("--quiet", "-q", action="store_true", help=what)


def on_terminal(quiet: bool = False) -> bool:
    """Whether live output (a progress bar, a status line) is shown: stderr is a terminal and not ``--quiet``."""
    return not quiet and sys.stderr.isatty()


class progress_bar:  # noqa: N801 - used like a function: ``with progress_bar(...) as report:``
    """A ``report(done, total)`` callback that draws a tqdm bar on a terminal, created at the first report (after the
    caller has checked its input), nothing otherwise; ``with`` closes it."""

    def __init__(self, desc: str, unit: str, enabled: bool) -> None:
        self._desc, self._unit, self._enabled = desc, unit, enabled
        self._bar: Any = None

    def __call__(self, done: int, total: int) -> None:
        if not self._enabled:
            return
        if self._bar is None:
            from tqdm import tqdm

            tqdm.monitor_interval = 0  # no monitor thread: callers may fork workers
            self._bar = tqdm(total=total, unit=self._unit, desc=self._desc, dynamic_ncols=True)
        if self._bar.total != total:
            self._bar.total = total
            self._bar.refresh()
        self._bar.update(done - self._bar.n)

    def __enter__(self) -> progress_bar:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.close()


def _writable_dir(folder: Path) -> Path:
    """The nearest existing folder at or above ``folder``; UsageError when it is not a writable directory."""
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"{probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"{probe} is not writable")
    return probe


def check_output_file(path: Path, option: str, *, create_parents: bool = False) -> None:
    """Before the work: ``path`` can be written (not a directory; its folder exists, or can be made with
    ``create_parents``, and is writable). UsageError naming ``option`` otherwise."""
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a directory, need a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{option} {path}: not writable")
    parent = path.parent
    if not parent.is_dir() and not create_parents:
        raise UsageError(f"{option} {path}: the directory {parent} does not exist")
    try:
        _writable_dir(parent)
    except UsageError as exc:
        raise UsageError(f"{option} {path}: {exc}") from None


def check_output_dir(path: Path, option: str) -> None:
    """Before the work: ``path`` is a writable directory or can be made one. UsageError naming ``option``."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: exists and is not a directory")
    try:
        _writable_dir(path)
    except UsageError as exc:
        raise UsageError(f"{option} {path}: {exc}") from None


def check_input_file(path: Path, what: str) -> None:
    """``path`` is a readable, non-empty file; UsageError naming ``what`` (e.g. ``trace``) otherwise."""
    if not path.exists():
        raise UsageError(f"{what} {path}: no such file")
    if path.is_dir():
        raise UsageError(f"{what} {path}: is a directory, need a file")
    if not os.access(path, os.R_OK):
        raise UsageError(f"{what} {path}: not readable")
    if path.stat().st_size == 0:
        raise UsageError(f"{what} {path}: the file is empty")


def client_ssl_context(cacert: Path | None) -> ssl.SSLContext | None:
    """An SSL context that also trusts ``cacert`` (PEM: a self-signed server certificate or its CA), or None for
    the default trust (which ``SSL_CERT_FILE`` and ``SSL_CERT_DIR`` change). UsageError for an unreadable file."""
    if cacert is None:
        return None
    check_input_file(cacert, "--cacert")
    context = ssl.create_default_context()
    try:
        context.load_verify_locations(cafile=str(cacert))
    except (ssl.SSLError, ValueError) as exc:
        raise UsageError(f"--cacert {cacert}: not a PEM certificate ({exc})") from None
    return context
