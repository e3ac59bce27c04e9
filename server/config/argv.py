"""``vvcast serve``'s command-line options, made from the option specs: every value is taken as text and read by
server.config.sources (so a bad one gives the same one-line error from the command line as from the environment),
booleans both ways (``--foveation`` / ``--no-foveation``), list options repeated."""

from __future__ import annotations

import argparse
from typing import Any

from server.config.server_config import defaults, field_types, specs
from server.config.values import optional, show

EPILOG = (
    "Every option is also an environment variable: VVCAST_ and the option's long name upper-cased, - -> _ "
    "(VVCAST_PORT, VVCAST_ICE_SERVER, VVCAST_FOVEATION=false); the command line wins. docs/server.md has the table."
)


def default_text(name: str) -> str:
    spec = specs()[name]
    return spec.default_text if spec.default_text is not None else show(defaults()[name])


def help_text(name: str) -> str:
    """The option's help with its accepted values and its real default."""
    spec = specs()[name]
    extra = f"; {spec.check.text}" if spec.check is not None and not spec.choices else ""
    return f"{spec.help} (default: {default_text(name)}{extra})".replace("%", "%%")


UNIT_METAVARS = {"_per_s": "N", "_ms": "MS", "_s": "S", "_kbps": "KBPS", "_mb": "MB", "_deg": "DEG", "_bytes": "BYTES"}


def metavar(name: str) -> str | None:
    """The option's value as --help names it: its choices, its spec's metavar, its unit, or N / NUM."""
    spec = specs()[name]
    if spec.choices:
        return "{" + ",".join(spec.choices) + "}"
    if spec.metavar:
        return spec.metavar
    unit = next((m for suffix, m in UNIT_METAVARS.items() if name.endswith(suffix)), None)
    kind, _ = optional(field_types()[name])
    return unit or {int: "N", float: "NUM"}.get(kind)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One argument per option that has a flag; the namespace gets each field's raw value, None when not given."""
    parser.epilog = EPILOG
    for name, spec in specs().items():
        if spec.flag is None:
            continue
        kind, _ = optional(field_types()[name])
        kwargs: dict[str, Any] = {"dest": name, "default": None, "help": help_text(name)}
        if kind is bool and spec.parse is None:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["metavar"] = metavar(name)
            if spec.repeat:
                kwargs["action"] = "append"
        parser.add_argument(spec.flag, **kwargs)


def cli_values(args: argparse.Namespace) -> dict[str, Any]:
    """The options given on the command line, by field."""
    return {name: value for name, value in vars(args).items() if name in specs() and value is not None}
