"""The server's configuration: :class:`ServerConfig`, whose fields are the ``vvcast serve`` options, each written
once (server_config.py); the command line, the ``VVCAST_<OPTION>`` variables (sources.py, argv.py) and
docs/server.md's table (doc_table.py) are made from it. Imports only the protocol."""

from __future__ import annotations

from server.config.server_config import BACKENDS, LOG_LEVELS, ServerConfig, specs
from server.config.sources import Loaded, from_env, load
from server.config.spec import ConfigError, OptionSpec
from server.config.values import is_loopback_host, parse_ice_servers
from server.protocol.constants import CODECS
from server.protocol.ice_server import IceServer


def env_name(option: str) -> str:
    """The environment variable of the option whose ServerConfig field is ``option``."""
    return specs()[option].env


def option_names() -> list[str]:
    """Every option's ServerConfig field name."""
    return list(specs())


__all__ = [
    "BACKENDS",
    "CODECS",
    "LOG_LEVELS",
    "ConfigError",
    "IceServer",
    "Loaded",
    "OptionSpec",
    "ServerConfig",
    "env_name",
    "from_env",
    "is_loopback_host",
    "load",
    "option_names",
    "parse_ice_servers",
    "specs",
]
