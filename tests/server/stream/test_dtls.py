"""DTLS between two real aiortc peers must complete: fails loudly if the cryptography/OpenSSL in use produces a
handshake aiortc cannot carry (cryptography 51 did: ICE connected, DTLS timed out; see server/stream/dtls.py)."""

from __future__ import annotations

import asyncio

import cryptography
import pytest
from aiortc import RTCConfiguration, RTCPeerConnection

from server.stream.dtls import cap_dtls_at_1_2, dtls_capped
from server.stream.ice import loopback_ice

pytestmark = pytest.mark.timeout(60)


def test_dtls_handshake_completes_between_two_aiortc_peers():
    cap_dtls_at_1_2()
    assert dtls_capped()

    async def main() -> str:
        a = RTCPeerConnection(RTCConfiguration(iceServers=[]))
        b = RTCPeerConnection(RTCConfiguration(iceServers=[]))
        channel = a.createDataChannel("check")
        got: asyncio.Future[str] = asyncio.get_running_loop().create_future()

        @b.on("datachannel")
        def on_channel(ch):
            ch.on("message", lambda msg: got.done() or got.set_result(msg))

        channel.on("open", lambda: channel.send("through DTLS"))
        with loopback_ice("127.0.0.1"):
            await a.setLocalDescription(await a.createOffer())
            await b.setRemoteDescription(a.localDescription)
            await b.setLocalDescription(await b.createAnswer())
        await a.setRemoteDescription(b.localDescription)
        try:
            return await asyncio.wait_for(got, 20)
        except TimeoutError:
            pytest.fail(
                f"DTLS did not complete between two aiortc peers (states {a.connectionState}/{b.connectionState},"
                f" cryptography {cryptography.__version__}); see server/stream/dtls.py and the recipe on DTLS 1.3"
            )
        finally:
            await a.close()
            await b.close()

    assert asyncio.run(main()) == "through DTLS"
