"""The station served from a background thread, for scripts, tests and benchmarks that drive a browser."""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time

from fwflock.gcs.live import LiveFlight
from fwflock.gcs.server import create_app

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "chrome")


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


class BackgroundServer:
    """``with BackgroundServer(flight) as s: ... s.url ...``: uvicorn on a free loopback port."""

    def __init__(self, flight: LiveFlight, host: str = "127.0.0.1", port: int | None = None) -> None:
        import uvicorn

        self.flight, self.host, self.port = flight, host, port or free_port(host)
        self.app = create_app(flight)
        config = uvicorn.Config(self.app, host=host, port=self.port, log_level="warning", ws_max_size=64 * 1024)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def station(self):
        return self.app.state.station

    def __enter__(self) -> BackgroundServer:
        self.thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() - t0 > 30:
                raise RuntimeError(f"the station did not start on {self.url}")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


__all__ = ["BackgroundServer", "chromium_path", "free_port"]
