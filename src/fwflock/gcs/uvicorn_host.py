"""Hosting the station on uvicorn: its settings, and a background server for scripts, tests and benchmarks.

The station itself (the ASGI app, the engine and the framer) is :mod:`fwflock.gcs.server`; this
module only runs it.

:func:`uvicorn_config` is the one place where the station's server is configured, for ``fwflock gcs``
and :class:`BackgroundServer` alike: HTTP/1.1 through h11 with a handshake timeout (a connection that
has not sent its request within ``GcsConfig.handshake_timeout`` seconds is closed, so half-open
sockets and unfinished requests cannot pile up), WebSocket pings that close a dead page, a 64 KiB
frame limit, and uvicorn's own TLS when a certificate is given.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import threading
import time
from pathlib import Path

from fwflock.gcs.access import Access, new_token
from fwflock.gcs.live import LiveFlight
from fwflock.gcs.server import create_app

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "chrome")
WS_PING_S = 5.0
"""Seconds between WebSocket pings, and to wait for the pong before a page counts as gone."""


def chromium_path() -> str | None:
    """A Chromium to drive: ``$FWFLOCK_CHROMIUM``, or the first of :data:`BROWSERS` on the PATH."""
    env = os.environ.get("FWFLOCK_CHROMIUM")
    if env:
        return env if shutil.which(env) else None
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def handshake_timeout_protocol(seconds: float) -> type:
    """uvicorn's h11 protocol, closing a connection that sends no complete request within ``seconds``."""
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class TimedH11Protocol(H11Protocol):
        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._handshake = self.loop.call_later(seconds, self._handshake_expired)

        def _handshake_expired(self) -> None:
            if self.scope is None and not self.transport.is_closing():  # no request yet: half-open or slow
                self.transport.close()

        def handle_events(self) -> None:
            super().handle_events()
            if self.scope is not None:
                self._handshake.cancel()

        def connection_lost(self, exc: Exception | None) -> None:
            self._handshake.cancel()
            super().connection_lost(exc)

    return TimedH11Protocol


def uvicorn_config(
    app,
    host: str,
    port: int,
    handshake_timeout: float,
    certfile: str | Path | None = None,
    keyfile: str | Path | None = None,
    log_level: str = "warning",
):
    """The station's :class:`uvicorn.Config` (see the module docstring)."""
    import uvicorn

    return uvicorn.Config(
        app, host=host, port=port, log_level=log_level, http=handshake_timeout_protocol(handshake_timeout),
        ws_max_size=64 * 1024, ws_ping_interval=WS_PING_S, ws_ping_timeout=WS_PING_S,
        ssl_certfile=str(certfile) if certfile else None, ssl_keyfile=str(keyfile) if keyfile else None,
    )  # fmt: skip


class BackgroundServer:
    """``with BackgroundServer(flight) as s: ... s.url ...``: uvicorn on a free loopback port.

    ``s.url`` is the printed URL, with the token (``token=None``: a new one); ``s.base`` is the
    server's address without it.
    """

    def __init__(
        self, flight: LiveFlight, host: str = "127.0.0.1", port: int | None = None, token: str | None = None
    ) -> None:
        import uvicorn

        self.flight, self.host, self.port = flight, host, port or free_port(host)
        self.token = token or new_token()
        self.access = Access.for_server(host, self.port, self.token)
        self.app = create_app(flight, access=self.access)
        config = uvicorn_config(self.app, host, self.port, flight.cfg.handshake_timeout)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def base(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def url(self) -> str:
        return f"{self.base}?token={self.token}"

    @property
    def station(self):
        return self.app.state.station

    def __enter__(self) -> BackgroundServer:
        self.thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() - t0 > 30:
                raise RuntimeError(f"the station did not start on {self.base}")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


__all__ = ["BackgroundServer", "chromium_path", "free_port", "handshake_timeout_protocol", "uvicorn_config"]
