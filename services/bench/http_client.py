"""A minimal asyncio HTTP/1.1 keep-alive client for the benchmarks.

Written by hand (not httpx) so that the client's own cost stays small beside the
servers' on a 2-core machine: it sends a request line, headers and a body, and reads the
status, ``Content-Length`` and ``Connection`` headers and the body.
"""

from __future__ import annotations

import asyncio


class KeepAliveHttp:
    """Keep-alive connections, at most ``size`` at once (a request waits for a free one)."""

    def __init__(self, host: str, port: int, size: int = 32) -> None:
        self.host, self.port = host, port
        self._idle: list[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = []
        self._slots = asyncio.Semaphore(size)

    @classmethod
    def for_url(cls, url: str, size: int = 32) -> KeepAliveHttp:
        """A client of ``http://HOST:PORT``."""
        host, port = url.split("//", 1)[1].rstrip("/").rsplit(":", 1)
        return cls(host, int(port), size)

    async def request(self, method: str, path: str, body: bytes | None = None) -> int:
        async with self._slots:
            reused = bool(self._idle)
            try:
                return await self._request(method, path, body)
            except ClosedByServer:
                if not reused:
                    raise ConnectionResetError("the gateway closed a new connection") from None
                return await self._request(method, path, body, fresh=True)

    async def _request(self, method: str, path: str, body: bytes | None,
                       fresh: bool = False) -> int:
        if fresh:
            self.close()
        reader, writer = (self._idle.pop() if self._idle
                          else await asyncio.open_connection(self.host, self.port))
        try:
            head = f"{method} {path} HTTP/1.1\r\nHost: {self.host}\r\n"
            if body is not None:
                head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
            writer.write(head.encode() + b"\r\n" + (body or b""))
            status_line = await reader.readline()
            if not status_line:  # an idle keep-alive connection the server had closed
                raise ClosedByServer
            length, close = 0, False
            while True:
                line = await reader.readline()
                if line in (b"\r\n", b""):
                    break
                name, _, value = line.partition(b":")
                name = name.strip().lower()
                if name == b"content-length":
                    length = int(value)
                elif name == b"connection" and value.strip().lower() == b"close":
                    close = True
            await reader.readexactly(length)
            status = int(status_line.split()[1])
        except BaseException:
            writer.close()
            raise
        if close:
            writer.close()
        else:
            self._idle.append((reader, writer))
        return status

    def close(self) -> None:
        for _, writer in self._idle:
            writer.close()
        self._idle.clear()


class ClosedByServer(ConnectionError):
    """The server closed the connection before answering (keep-alive timeout)."""
