"""aioice's host addresses, with loopback addresses added: the wrap of ``aioice.ice.get_host_addresses``.

aioice leaves 127.0.0.1 out of its host candidates; :func:`offer_loopback` adds the addresses given (the policy of
when to do so is server/stream/ice.py's)."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

from server.rtc import names

LOG = logging.getLogger("vvcast.rtc")
names.register(names.function(names.LOOPBACK_ICE, "aioice.ice", "get_host_addresses", ("use_ipv4", "use_ipv6")))
_MARK = "_vvcast_loopback"
#: the loopback addresses aioice is made to offer, in the order given
_ADDRESSES: list[str] = []


def loopback_offered() -> bool:
    """Whether aioice's host-address lookup is wrapped (loopback addresses offered)."""
    import aioice.ice

    return bool(getattr(aioice.ice.get_host_addresses, _MARK, False))


def offer_loopback(address: str) -> bool:
    """Make aioice offer a host candidate on the IPv4 loopback ``address`` too (process-wide, idempotent); False
    when the protection is switched off."""
    if not names.require(names.LOOPBACK_ICE):
        return False
    import aioice.ice

    if address not in _ADDRESSES:
        _ADDRESSES.append(address)
        LOG.info("ICE: offering loopback (%s) host candidates", address)
    if loopback_offered():
        return True
    original: Callable[[bool, bool], list[str]] = aioice.ice.get_host_addresses

    @functools.wraps(original)
    def get_host_addresses(use_ipv4: bool, use_ipv6: bool) -> list[str]:
        addresses = list(original(use_ipv4, use_ipv6))
        if use_ipv4:
            addresses += [a for a in _ADDRESSES if a not in addresses]
        return addresses

    setattr(get_host_addresses, _MARK, True)
    aioice.ice.get_host_addresses = get_host_addresses
    return True
