"""The OPC UA guard on its own: chunk headers read as they pass, the message rate held."""

from __future__ import annotations

import asyncio

from appliance.outputs.opcua_guard import ChunkScanner, Guard


def chunk(kind: bytes, body: bytes = b"", declared: int | None = None) -> bytes:
    size = 8 + len(body) if declared is None else declared
    return kind + b"F" + size.to_bytes(4, "little") + body


def test_the_scanner_follows_chunks_split_anywhere_and_stops_at_a_bad_header():
    scanner = ChunkScanner(max_bytes=1000)
    stream = chunk(b"HEL", b"x" * 20) + chunk(b"MSG", b"y" * 100) + chunk(b"CLO")
    for i in range(0, len(stream), 3):  # three bytes at a time
        assert scanner.feed(stream[i:i + 3])
    assert scanner.chunks == 3 and scanner.first == b"HEL"
    assert not ChunkScanner(1000).feed(chunk(b"HEL", declared=2**32 - 1))  # a 4 GiB Hello
    assert not ChunkScanner(10**9).feed(chunk(b"HEL", declared=9000))  # a Hello is at most 8 KiB
    big = ChunkScanner(1000)
    assert big.feed(chunk(b"HEL")) and not big.feed(chunk(b"MSG", declared=1001))
    assert "1001 bytes" in big.problem
    assert not ChunkScanner(1000).feed(b"GET / HTTP/1.1\r\n")


def test_a_client_over_its_message_rate_waits_and_loses_nothing():
    async def scenario() -> tuple[int, int]:
        received = bytearray()

        async def echo(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            while data := await reader.read(65536):
                received.extend(data)
            writer.close()

        inner = await asyncio.start_server(echo, "127.0.0.1", 0)
        guard = Guard(("127.0.0.1", inner.sockets[0].getsockname()[1]), 10_000, 8, 5.0,
                      max_messages_per_s=50)
        await guard.start("127.0.0.1", 0)
        port = guard._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
        _, writer = await asyncio.open_connection("127.0.0.1", port)
        sent = chunk(b"HEL", b"h" * 24) + b"".join(chunk(b"MSG", b"m" * 8) for _ in range(120))
        for i in range(0, len(sent), 64):
            writer.write(sent[i:i + 64])
            await writer.drain()
            await asyncio.sleep(0)
        deadline = asyncio.get_running_loop().time() + 10
        while len(received) < len(sent) and asyncio.get_running_loop().time() < deadline:
            await asyncio.sleep(0.05)
        writer.close()
        await guard.stop()
        inner.close()
        await inner.wait_closed()
        return len(received) - len(sent), guard.counters.throttled

    missing, throttled = asyncio.run(scenario())
    assert missing == 0 and throttled >= 1
