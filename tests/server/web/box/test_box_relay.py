"""The front's WebSocket relay on real sockets (two aiohttp apps on 127.0.0.1 in this process: a worker that
echoes, and a front that relays to it): messages both ways, close codes and reasons passed through both ways, and a
worker that vanishes without a close frame reaching its client as 1012 "service restart"."""

from __future__ import annotations

import asyncio

import aiohttp
from aiohttp import WSMsgType, web

from server.web.box.relay import relay


async def _site(app: web.Application) -> tuple[web.AppRunner, str]:
    runner = web.AppRunner(app)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    host, port = runner.addresses[0][:2]
    return runner, f"ws://{host}:{port}/ws"


def _run(check) -> None:
    async def main():
        heard: list[int | None] = []

        async def worker_ws(request: web.Request) -> web.WebSocketResponse:
            ws = web.WebSocketResponse()
            await ws.prepare(request)
            async for msg in ws:
                if msg.type == WSMsgType.TEXT and msg.data == "close-me":
                    await ws.close(code=4001, message=b"bye")
                elif msg.type == WSMsgType.TEXT and msg.data == "vanish":
                    assert request.transport is not None
                    request.transport.abort()
                elif msg.type == WSMsgType.TEXT:
                    await ws.send_str("echo " + msg.data)
                elif msg.type == WSMsgType.BINARY:
                    await ws.send_bytes(msg.data[::-1])
            heard.append(ws.close_code)
            return ws

        worker_app = web.Application()
        worker_app.router.add_get("/ws", worker_ws)
        worker_runner, worker_url = await _site(worker_app)

        async def front_ws(request: web.Request) -> web.WebSocketResponse:
            upstream = await client[0].ws_connect(worker_url)
            ws = web.WebSocketResponse()
            await ws.prepare(request)
            await relay(ws, upstream, "test")
            return ws

        client: list[aiohttp.ClientSession] = []
        front_app = web.Application()
        front_app.router.add_get("/ws", front_ws)
        async with aiohttp.ClientSession() as http:
            client.append(http)
            front_runner, front_url = await _site(front_app)
            try:
                await check(http, front_url, heard)
            finally:
                await front_runner.cleanup()
                await worker_runner.cleanup()

    asyncio.run(asyncio.wait_for(main(), 30))


def test_messages_go_both_ways_and_the_clients_close_code_reaches_the_worker():
    async def check(http, url, heard):
        ws = await http.ws_connect(url)
        await ws.send_str("pose")
        assert (await ws.receive(timeout=5)).data == "echo pose"
        await ws.send_bytes(b"\x01\x02\x03")
        assert (await ws.receive(timeout=5)).data == b"\x03\x02\x01"
        await ws.close(code=4002, message=b"headset off")
        for _ in range(100):
            if heard:
                break
            await asyncio.sleep(0.05)
        assert heard == [4002]

    _run(check)


def test_the_workers_close_code_and_reason_reach_the_client():
    async def check(http, url, heard):
        ws = await http.ws_connect(url)
        await ws.send_str("close-me")
        msg = await ws.receive(timeout=5)
        assert msg.type == WSMsgType.CLOSE and (msg.data, msg.extra) == (4001, "bye")

    _run(check)


def test_a_worker_that_vanishes_asks_its_client_to_reconnect():
    async def check(http, url, heard):
        ws = await http.ws_connect(url)
        await ws.send_str("vanish")
        msg = await ws.receive(timeout=5)
        assert msg.type == WSMsgType.CLOSE and (msg.data, msg.extra) == (1012, "worker restart: reconnect")

    _run(check)
