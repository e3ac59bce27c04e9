"""A ServerConfig from the command line and the ``VVCAST_<OPTION>`` environment variables: for each option the
command line wins, then its variable, then the default. Only the value that wins is read, so a bad variable that a
command-line option overrides does no harm. Errors name the option as it was given (``--port`` or ``VVCAST_PORT``);
misspelt or deprecated variables and serving beyond loopback without a token give warnings."""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.config.server_config import ServerConfig, check_values, defaults, field_types, specs
from server.config.spec import ENV_PREFIX, ConfigError
from server.config.values import parse_text

#: VVCAST_* variables that other parts of the project read, not ``vvcast serve``: no warning when they are set
OTHER_VARIABLES: dict[str, str] = {
    **dict.fromkeys(
        ("VVCAST_DATA_DIR", "VVCAST_TLS", "VVCAST_TLS_NAMES", "VVCAST_TURN_URLS", "VVCAST_HEALTHZ_URL_FILE"),
        "docker/entrypoint.sh",
    ),
    **dict.fromkeys(("VVCAST_PUBLIC_HOST", "VVCAST_MEM_LIMIT", "VVCAST_TURN_MEM_LIMIT", "VVCAST_NODE_PORT"), "compose"),
    **dict.fromkeys(
        (
            "VVCAST_FLEET_BIND",
            "VVCAST_FLEET_STATS_BIND",
            "VVCAST_NODE1",
            "VVCAST_NODE2",
            "VVCAST_NODE3",
            "VVCAST_NODE_CAPACITY",
            "VVCAST_RENDER_SERVICE",
        ),
        "the fleet's front door (docker/haproxy, docker/k8s)",
    ),
    **dict.fromkeys(
        (
            "VVCAST_TURN_PORT",
            "VVCAST_TURN_MIN_PORT",
            "VVCAST_TURN_MAX_PORT",
            "VVCAST_TURN_EXTERNAL_IP",
            "VVCAST_TURN_PEERS",
            "VVCAST_TURN_ALLOWED_PEER_IPS",
            "VVCAST_TURN_LISTEN_IPS",
            "VVCAST_TURN_RELAY_IPS",
            "VVCAST_TURN_REALM",
            "VVCAST_TURN_MAX_BPS",
            "VVCAST_TURN_TOTAL_QUOTA",
            "VVCAST_TURN_USER_QUOTA",
            "VVCAST_TURN_CONFIG_FILE",
            "VVCAST_TURN_PIDFILE",
            "VVCAST_TURN_USERDB",
        ),
        "the TURN relay's image (docker/turn)",
    ),
    # refused by docker/entrypoint.sh with a message of its own
    **dict.fromkeys(("VVCAST_TURN_USER", "VVCAST_TURN_PASSWORD"), "docker/entrypoint.sh"),
    **dict.fromkeys(("VVCAST_NETNS", "VVCAST_E2E_IN_NETNS"), "benchmarks"),
    **dict.fromkeys(("VVCAST_SCREENSHOT_DIR", "VVCAST_SCREENSHOT_OUT"), "tests/browser"),
}
#: variables under this prefix belong to the tests
TEST_PREFIX = "VVCAST_TEST_"


@dataclass(frozen=True)
class Loaded:
    """The configuration, where each option came from, and what to warn about."""

    config: ServerConfig
    labels: dict[str, str]  # field -> "--port", "VVCAST_PORT", or the flag when it is the default
    warnings: tuple[str, ...] = ()

    def label(self, name: str) -> str:
        return self.labels[name]


def _env_value(name: str, environ: Mapping[str, str], warnings: list[str]) -> tuple[str, str] | None:
    """``(variable, text)`` of the option's variable (or a deprecated alias) that is set and not empty."""
    spec = specs()[name]
    given = [(var, environ[var]) for var in (spec.env, *spec.env_aliases) if environ.get(var, "").strip()]
    for var, _ in given:
        if var != spec.env:
            used = given[0][0]
            warnings.append(
                f"{var} is deprecated: use {spec.env}" + ("" if used == var else f" ({var} is ignored, {used} is set)")
            )
    return given[0] if given else None


def unknown_variables(environ: Mapping[str, str]) -> list[str]:
    """A warning for each ``VVCAST_*`` variable that nothing reads, with the closest option's variable."""
    known = {n for s in specs().values() for n in (s.env, *s.env_aliases)}
    out = []
    for var in sorted(environ):
        if not var.startswith(ENV_PREFIX) or var in known or var in OTHER_VARIABLES or var.startswith(TEST_PREFIX):
            continue
        close = difflib.get_close_matches(var, sorted(known), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]}?)" if close else ""
        out.append(f"{var} is not a vvcast serve option and is ignored{hint}")
    return out


def _from_cli(name: str, raw: Any, label: str) -> Any:
    kind = field_types()[name]
    if isinstance(raw, bool):
        return raw
    if isinstance(raw, list):  # a repeated option: each occurrence adds to the list
        out: tuple[Any, ...] = ()
        for item in raw:
            out += parse_text(kind, specs()[name], item, label)
        return out
    return parse_text(kind, specs()[name], raw, label)


def _check_exists(name: str, value: Any, label: str) -> None:
    kind = specs()[name].exists
    if kind is None or value is None:
        return
    path = Path(value)
    ok = path.is_file() if kind == "file" else path.is_dir() if kind == "dir" else path.exists()
    if not ok:
        what = {"file": "no such file", "dir": "no such directory"}.get(kind, "no such file or directory")
        raise ConfigError(f"{label}: {path}: {what}")


def load(
    cli: Mapping[str, Any] | None = None, environ: Mapping[str, str] | None = None, *, check_paths: bool = True
) -> Loaded:
    """The configuration from ``cli`` (field -> what the parser got: text, a list of texts for a repeated
    option, a bool for a flag; None or absent: not given) and ``environ`` (default: os.environ)."""
    cli = cli or {}
    environ = os.environ if environ is None else environ
    unknown = set(cli) - set(specs())
    if unknown:
        raise ConfigError(f"unknown option(s): {', '.join(sorted(unknown))}")
    warnings: list[str] = []
    values = defaults()
    labels: dict[str, str] = {}
    for name, spec in specs().items():
        raw = cli.get(name)
        if raw is not None and spec.flag is not None:
            label = spec.flag
            values[name] = _from_cli(name, raw, label)
        elif (given := _env_value(name, environ, warnings)) is not None:
            label, text = given
            values[name] = parse_text(field_types()[name], spec, text, label)
        else:
            labels[name] = spec.label
            continue
        labels[name] = label
        if check_paths:
            _check_exists(name, values[name], label)
    check_values(values, labels.__getitem__)
    config = ServerConfig(**values)
    warnings += unknown_variables(environ)
    if not config.is_loopback and config.token is None:
        warnings.append(
            f"serving on {config.host}, beyond loopback, without a token: anyone who reaches the port can open "
            "sessions (set --token or VVCAST_TOKEN)"
        )
    return Loaded(config, labels, tuple(warnings))


def from_env(environ: Mapping[str, str] | None = None) -> ServerConfig:
    """The defaults overridden by every ``VVCAST_<OPTION>`` variable that is set (paths are not checked)."""
    return load({}, environ, check_paths=False).config
