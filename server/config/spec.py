"""What one ``vvcast serve`` option is: its command-line flag, environment variable, help, accepted values and
checks. Each option is declared once, as a field of :class:`~server.config.server_config.ServerConfig` made with
:func:`option`; the argument parser, the environment reading and docs/server.md's table are all made from these."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

ENV_PREFIX = "VVCAST_"


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the option as the user gave it (``--port`` or
    ``VVCAST_PORT``)."""


@dataclass(frozen=True)
class Check:
    """A test of one option's value: ``text`` says what is accepted (for --help and the docs' table), ``problem``
    returns what is wrong with a value (``"is not in 0..65535"``), or None when it is fine."""

    text: str
    problem: Callable[[Any], str | None]


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def in_range(lo: float, hi: float, *, hi_open: bool = False) -> Check:
    """``lo <= value <= hi`` (``< hi`` with ``hi_open``)."""
    text = f"[{lo:g}, {hi:g})" if hi_open else f"{lo:g}..{hi:g}"

    def problem(value: Any) -> str | None:
        ok = _finite(value) and lo <= value and (value < hi if hi_open else value <= hi)
        return None if ok else f"is not in {text}"

    return Check(text, problem)


def at_least(lo: float) -> Check:
    return Check(f">= {lo:g}", lambda v: None if _finite(v) and v >= lo else f"must be >= {lo:g}")


def above(lo: float) -> Check:
    return Check(f"> {lo:g}", lambda v: None if _finite(v) and v > lo else f"must be > {lo:g}")


def even_at_least(lo: int) -> Check:
    return Check(
        f"even, >= {lo}",
        lambda v: None if _finite(v) and v >= lo and v % 2 == 0 else f"must be an even number >= {lo}",
    )


def min_length(n: int) -> Check:
    return Check(
        f"{n}+ characters", lambda v: None if len(v) >= n else f"is too short: at least {n} characters are needed"
    )


NOT_EMPTY = Check("not empty", lambda v: None if v else "is empty (leave it unset instead)")


@dataclass(frozen=True)
class OptionSpec:
    """How one ServerConfig field is given. ``flag`` None: only an environment variable (e.g. a secret, which a
    command line would show to every user of the machine in ``ps``)."""

    flag: str | None
    help: str
    metavar: str | None = None
    choices: tuple[str, ...] = ()
    check: Check | None = None
    # checked by ``vvcast serve`` before it starts (not when a test builds a ServerConfig): "file", "dir", "path"
    exists: str | None = None
    default_text: str | None = None  # the default as --help and the docs say it, when not the field's value
    more: str = ""  # said in docs/server.md's table after ``help``
    env_aliases: tuple[str, ...] = ()  # older variable names, still read, with a deprecation warning
    env_name: str | None = None  # only for an option without a flag: its variable
    parse: Callable[[str, str], Any] | None = None  # (text, label) -> value, for a type the field's cannot say
    repeat: bool = False  # a list option: the flag may be given again, each adding to the list
    secret: bool = False  # never shown (in a ServerConfig's repr or an error)

    @property
    def env(self) -> str:
        """The option's variable: ``VVCAST_`` and the long name upper-cased, ``-`` -> ``_``."""
        if self.flag is None:
            assert self.env_name is not None
            return self.env_name
        return ENV_PREFIX + self.flag.removeprefix("--").upper().replace("-", "_")

    @property
    def label(self) -> str:
        """How an error names the option when it did not come from a source the user wrote."""
        return self.flag or self.env

    def accepted(self) -> str:
        """What values are accepted, for --help and the docs ('' when any of the type's)."""
        if self.choices:
            return ", ".join(self.choices)
        return self.check.text if self.check is not None else ""


def option(default: Any, help: str, *, flag: str | None = "", **spec: Any) -> Any:
    """A ServerConfig field that is a ``vvcast serve`` option. ``flag`` '' (the default): ``--`` and the field's
    name with ``_`` -> ``-``, filled in by :func:`specs`; None: an environment variable only (give ``env_name``)."""
    the_spec = OptionSpec(flag=flag, help=help, **spec)  # type: ignore[arg-type]
    return dataclasses.field(default=default, repr=not the_spec.secret, metadata={"option": the_spec})


def field_spec(f: dataclasses.Field[Any]) -> OptionSpec:
    """The field's spec, with its flag filled in from the field's name when :func:`option` left it ''."""
    spec: OptionSpec = f.metadata["option"]
    if spec.flag == "":
        spec = dataclasses.replace(spec, flag="--" + f.name.replace("_", "-"))
    return spec
