"""The ``vvcast`` command line.

Each subcommand lives in its own module, which exposes ``configure(parser)`` and ``run(args) -> int``. Only the
chosen subcommand's module is imported, so ``vvcast eval`` never loads aiortc or OpenGL.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
from typing import NoReturn

#: subcommand -> (module, one-line description)
COMMANDS: dict[str, tuple[str, str]] = {
    "eval": ("predictor.evaluation.cli", "evaluate pose predictors offline on recorded traces"),
    "serve": ("server.web.serve_cli", "run the render server (WebSocket + WebRTC)"),
    "replay": ("headset.cli", "replay a recorded trace as a fake headset against a server"),
    "report": ("headset.report.cli", "an HTML report (table and plots) of replays written with --json"),
    "score": ("headset.score.cli", "rescore the picture seen in a replay written with --score, without a server"),
    "assets": ("assets.cli", "build or check the demo assets, or import a volumetric capture"),
}


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (``vvcast serve: error: ...``, exit 2) instead of the whole
    usage first: a command with forty options would print forty lines before saying what was wrong."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} ('{self.prog} --help' lists the options)\n")


def version() -> str:
    """The installed package's version ("vvcast 0.1.0")."""
    try:
        return f"vvcast {importlib.metadata.version('vvcast')}"
    except importlib.metadata.PackageNotFoundError:
        return "vvcast (not installed: run pip install -e .)"


def _top_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="vvcast",
        description="vvcast: cloud rendering for mixed reality with head-motion prediction.",
        epilog="Run 'vvcast COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action="version", version=version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        parser = _top_parser()
        if not argv or argv[0] in ("-h", "--help"):
            parser.print_help()
            return 0 if argv else 2
        if argv[0] == "--version":
            print(version())
            return 0
        parser.error(f"unknown command {argv[0]!r}; choose from {', '.join(COMMANDS)}")
    from server.cli_common import RunFailure, UsageError, print_error

    name = argv[0]
    prog = f"vvcast {name}"
    try:
        module = importlib.import_module(COMMANDS[name][0])
        # no abbreviations: `--turn-secret X` must not be taken as `--turn-secret-file X` (and echo X in the error)
        parser = _Parser(prog=prog, description=COMMANDS[name][1], allow_abbrev=False)
        module.configure(parser)
        args = parser.parse_args(argv[1:])
        return int(module.run(args) or 0)
    except (UsageError, RunFailure) as exc:  # the convention of every command (server/cli_common.py, docs/cli.md)
        print_error(prog, exc)
        return exc.exit_code
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's status for SIGINT
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
