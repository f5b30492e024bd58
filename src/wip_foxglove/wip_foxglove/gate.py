"""The server's front door: a TCP relay that enforces the client limit and bounds a flood.

The Foxglove SDK's WebSocket server has no hook to refuse a connection, so it listens on an
ephemeral loopback port and clients reach it only through this relay (asyncio, a thread of
its own): a connection beyond ChannelBook.max_clients is answered ``503 Service
Unavailable`` before any WebSocket handshake, and a client sending more than
``flood_bytes`` within ``flood_window`` seconds is cut off. Both are counted in the book and
logged. Bytes are relayed unchanged in both directions; a client that vanishes mid-message
closes its backend connection, which the SDK sees as a reset (counted from its log).
"""
from __future__ import annotations

import asyncio
import logging
import threading
import time
from typing import Callable

from .book import ABRUPT, ChannelBook

REFUSAL = (b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain\r\n"
           b"Connection: close\r\nContent-Length: %d\r\n\r\n%s")


# The SDK's messages that say a client misbehaved (logged as a warning, besides counted).
_MISCONDUCT = ("invalid_message", *ABRUPT)


class SdkLogCounter(logging.Handler):
    """The SDK's log records (foxglove.*): each client event counted in the book."""

    def __init__(self, book: ChannelBook, lock: threading.Lock, warn: Callable[[str], None]):
        super().__init__(logging.INFO)
        self.book, self.book_lock, self.warn = book, lock, warn

    def emit(self, record) -> None:
        msg = record.getMessage()
        with self.book_lock:      # not self.lock: that is logging.Handler's own
            kind = self.book.sdk_event(msg)
            n = self.book.counts[kind] if kind else 0
        if kind in _MISCONDUCT:
            self.warn(f"client: {msg} ({kind}: {n} so far)")


def listen_to_sdk(book: ChannelBook, lock: threading.Lock, warn: Callable[[str], None]
                  ) -> SdkLogCounter:
    """Count the SDK's client events in book, from its log (it has no other hook for them)."""
    import foxglove
    handler = SdkLogCounter(book, lock, warn)
    sdk_log = logging.getLogger("foxglove")
    sdk_log.addHandler(handler)
    sdk_log.propagate = False
    foxglove.set_log_level("INFO")
    return handler


class FloodMeter:
    """Bytes a client sent within the last window; over the bound means flooding."""

    def __init__(self, limit: int, window: float, clock: Callable[[], float] = time.monotonic):
        self.limit, self.window, self.clock = limit, window, clock
        self.start = clock()
        self.bytes = 0

    def add(self, n: int) -> bool:
        """Count n bytes; True if the client is over the bound."""
        now = self.clock()
        if now - self.start >= self.window:
            self.start, self.bytes = now, 0
        self.bytes += n
        return self.bytes > self.limit


class Gate:
    """Listen on (host, port) and relay each admitted connection to the backend port."""

    def __init__(self, book: ChannelBook, host: str, port: int, backend_port: int,
                 log: Callable[[str], None], flood_bytes: int = 8 << 20,
                 flood_window: float = 1.0, lock: threading.Lock | None = None):
        self.book, self.host, self.port = book, host, port
        self.backend_port = backend_port
        self.log = log
        self.flood_bytes, self.flood_window = flood_bytes, flood_window
        self.loop = asyncio.new_event_loop()
        self.server = None
        self._lock = lock or threading.Lock()     # the book is shared with other threads
        self._thread = threading.Thread(target=self.loop.run_forever, name="foxglove-gate",
                                        daemon=True)

    def start(self) -> int:
        """Bind and start relaying; return the bound port (OSError if it cannot bind)."""
        fut = asyncio.run_coroutine_threadsafe(
            asyncio.start_server(self._client, self.host, self.port), self.loop)
        self._thread.start()
        self.server = fut.result(10)
        return self.server.sockets[0].getsockname()[1]

    def stop(self) -> None:
        async def close():
            self.server.close()
        if self.server is not None:
            asyncio.run_coroutine_threadsafe(close(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5)

    def _count(self, fn, *a):
        with self._lock:
            return fn(*a)

    async def _client(self, reader, writer) -> None:
        peer = writer.get_extra_info("peername")
        if not self._count(self.book.admit):
            body = (f"wip-foxglove: client limit {self.book.max_clients} reached\n").encode()
            self.log(f"client {peer} refused: the limit of {self.book.max_clients} clients "
                     "is reached")
            try:
                writer.write(REFUSAL % (len(body), body))
                await writer.drain()
            except OSError:
                pass
            writer.close()
            return
        why = "closed"
        try:
            b_reader, b_writer = await asyncio.open_connection("127.0.0.1", self.backend_port)
        except OSError as e:
            self.log(f"client {peer}: the WebSocket server is not reachable ({e})")
            self._count(self.book.leave, "backend_unreachable")
            writer.close()
            return
        meter = FloodMeter(self.flood_bytes, self.flood_window)
        up = asyncio.ensure_future(self._pump(reader, b_writer, meter))
        down = asyncio.ensure_future(self._pump(b_reader, writer, None))
        done, pending = await asyncio.wait((up, down), return_when=asyncio.FIRST_COMPLETED)
        for t in pending:
            t.cancel()
        if up in done and up.result() == "flood":
            why = "flooding"
            self.log(f"client {peer} cut off: more than {self.flood_bytes} bytes in "
                     f"{self.flood_window:g} s")
        for w in (writer, b_writer):
            w.close()
        self._count(self.book.leave, why)

    @staticmethod
    async def _pump(reader, writer, meter: FloodMeter | None) -> str:
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    return "eof"
                if meter is not None and meter.add(len(data)):
                    return "flood"
                writer.write(data)
                await writer.drain()
        except (OSError, asyncio.IncompleteReadError):
            return "error"
