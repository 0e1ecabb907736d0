"""``fwflock gcs``: the ground control station's ASGI app (Starlette on uvicorn).

``GET /`` serves the page (static files in the package, no build step), ``/ws`` is the one WebSocket
(protocol in docs/gcs.md), and ``/trajectory.csv`` and ``/summary.json`` download the flight.

One engine task owns the :class:`~fwflock.gcs.live.LiveFlight`. It flies a decision step every
``dt / time_factor`` wall-clock seconds, in a worker thread, and in between sends every page the
squad's state ``display_hz`` times a second. The step is computed when it starts, so what a page
shows is the state interpolated between the last two steps at the current simulated time, and a
command takes effect at the next step. Client messages are validated on arrival and queued; the
engine applies them between steps. One page holds the stick (the first to connect, or the last to
send ``take_control``); the others watch.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import math
import time
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
from starlette.applications import Starlette
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from fwflock.config import TIME_FACTORS, ConfigError, LinkConfig
from fwflock.gcs.live import CONTROLLERS, LiveFlight
from fwflock.gcs.protocol import CommandParser

STATIC = resources.files("fwflock.gcs") / "static"


def _links_text(links: LinkConfig | None) -> str | None:
    """The page's one-line description of imperfect radio links, or None when they are perfect."""
    if links is None:
        return None
    noise = f", noise {links.position_noise:g} m" if links.position_noise > 0 else ""
    commands = ", commands to every follower" if links.commands else ""
    return f"links: delay {links.delay} step(s), loss {100 * links.loss:g} %{noise}{commands}"


class TokenBucket:
    """``rate`` messages per second sustained, ``burst`` at once."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, burst
        self.tokens, self.at = float(burst), time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate)
        self.at = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


@dataclass(eq=False)
class Client:
    ws: WebSocket
    id: int
    bucket: TokenBucket
    outbox: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(maxsize=4))


def _interpolate(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    """States between two steps: positions and speeds linearly, headings the short way round."""
    out = a + alpha * (b - a)
    dpsi = (b[:, 2] - a[:, 2] + math.pi) % (2 * math.pi) - math.pi
    out[:, 2] = (a[:, 2] + alpha * dpsi + math.pi) % (2 * math.pi) - math.pi
    return out


class Station:
    """The flight, its pages and the engine that flies it in real time."""

    def __init__(self, flight: LiveFlight, controllers: tuple[str, ...] = CONTROLLERS) -> None:
        self.flight, self.cfg = flight, flight.cfg
        self.controllers = tuple(dict.fromkeys((flight.checkpoint, *controllers)))
        self.parser = CommandParser(flight.world, self.cfg.max_followers, self.controllers)
        self.clients: list[Client] = []
        self.holder: Client | None = None
        self.queue: asyncio.Queue[tuple[Client | None, Any]] = asyncio.Queue()
        self.paused = False
        self.time_factor = self.cfg.time_factor
        self.next_id = 0
        self.late_steps = 0
        self.task: asyncio.Task | None = None

    # --- pages -------------------------------------------------------------------------------
    def hello(self, client: Client) -> dict[str, Any]:
        f, w, r = self.flight, self.flight.world, self.flight.reward_cfg
        return {
            "type": "hello",
            "client": client.id,
            "holder": self.holder.id if self.holder else None,
            "backend": self.cfg.backend,
            "controllers": list(self.controllers),
            "controller": f.checkpoint,
            "dt": w.dt,
            "d1": r.d1,
            "d2": r.d2,
            "collision_distance": r.collision_distance,
            "roll_bound_deg": round(math.degrees(w.roll_bound), 9),
            "v_min": w.v_min,
            "v_max": w.v_max,
            "roll_step_deg": self.cfg.roll_step_deg,
            "speed_step": self.cfg.speed_step,
            "max_followers": self.cfg.max_followers,
            "time_factors": [int(x) for x in TIME_FACTORS],
            "limits": {
                "max_message_bytes": self.cfg.max_message_bytes,
                "max_messages_per_s": self.cfg.max_messages_per_s,
                "message_burst": self.cfg.message_burst,
            },
        }

    async def serve(self, ws: WebSocket) -> None:
        await ws.accept()
        if len(self.clients) >= self.cfg.max_clients:
            await ws.send_json({"type": "error", "message": f"at most {self.cfg.max_clients} pages at once"})
            await ws.close(code=1013)
            return
        client = Client(ws, self.next_id, TokenBucket(self.cfg.max_messages_per_s, self.cfg.message_burst))
        self.next_id += 1
        self.clients.append(client)
        if self.holder is None:
            self.holder = client
        sender = asyncio.create_task(self._send_loop(client))
        try:
            await ws.send_json(self.hello(client))
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                if not client.bucket.take():
                    await self._error(client, f"more than {self.cfg.max_messages_per_s:g} messages/s: closing")
                    await ws.close(code=1008, reason="message rate limit")
                    break
                await self._handle(client, msg)
        except (WebSocketDisconnect, RuntimeError):
            pass  # the page went away mid-send
        finally:
            sender.cancel()
            self._drop(client)

    def _drop(self, client: Client) -> None:
        if client in self.clients:
            self.clients.remove(client)
        if self.holder is client:
            self.holder = self.clients[0] if self.clients else None

    async def _error(self, client: Client, message: str) -> None:
        with contextlib.suppress(Exception):
            await client.ws.send_json({"type": "error", "message": message})

    async def _handle(self, client: Client, msg: dict[str, Any]) -> None:
        text = msg.get("text")
        if text is None:
            await self._error(client, "binary frames are not accepted: send JSON text")
            return
        if len(text.encode()) > self.cfg.max_message_bytes:
            await self._error(client, f"message of {len(text.encode())} bytes; at most {self.cfg.max_message_bytes}")
            return
        cmd, err = self.parser.parse(text)
        if err is not None:
            await self._error(client, err)
            return
        if cmd.type == "take_control":
            self.holder = client
            return
        if client is not self.holder:
            await self._error(client, f"page {client.id} is watching; page {self.holder.id} holds the stick")
            return
        await self.queue.put((client, cmd))

    async def _send_loop(self, client: Client) -> None:
        """Frames to one page; a slow page skips frames instead of holding the engine up."""
        while True:
            frame = await client.outbox.get()
            await client.ws.send_text(frame)

    def broadcast(self, frame: dict[str, Any]) -> None:
        text = json.dumps(frame, allow_nan=False, separators=(",", ":"))
        for c in list(self.clients):
            if c.ws.client_state != WebSocketState.CONNECTED:
                continue
            if c.outbox.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    c.outbox.get_nowait()  # drop the oldest frame
            c.outbox.put_nowait(text)

    # --- commands ----------------------------------------------------------------------------
    def apply(self, cmd: Any) -> None:
        """One validated command (the engine calls this between steps)."""
        f, kind = self.flight, cmd.type
        if kind == "setpoint":
            f.set_command(
                None if cmd.roll_deg is None else math.radians(cmd.roll_deg),
                cmd.airspeed,
            )
        elif kind == "level":
            f.set_command(roll=0.0)
        elif kind == "join":
            f.join()
        elif kind == "leave":
            f.leave(cmd.id)
        elif kind == "pause":
            self.paused = cmd.paused
        elif kind == "reset":
            f.reset()
        elif kind == "time_factor":
            self.time_factor = float(cmd.value)
        elif kind == "controller":
            f.set_controller(cmd.name)

    # --- the engine --------------------------------------------------------------------------
    def frame(self, states: np.ndarray, sim_t: float) -> dict[str, Any]:
        f = self.flight
        ids = f.ids()
        lead = states[0]
        fol = states[1:][ids]
        rho = np.hypot(fol[:, 0] - lead[0], fol[:, 1] - lead[1]) if ids else np.zeros(0)
        gap = math.nan
        if len(ids) > 1:
            d = np.hypot(fol[:, None, 0] - fol[None, :, 0], fol[:, None, 1] - fol[None, :, 1])
            gap = float(d[np.triu_indices(len(ids), 1)].min())
        budget_ms = 1000.0 * f.world.dt / self.time_factor
        steps_ms = 1000.0 * np.array(f.step_s[-50:]) if f.step_s else np.zeros(1)
        return {
            "type": "state",
            "t": round(sim_t, 3),
            "step": f.t,
            "paused": self.paused,
            "time_factor": self.time_factor,
            "controller": f.checkpoint,
            "controller_name": f.controller,
            "holder": self.holder.id if self.holder else None,
            "leader": [round(float(v), 4) for v in lead],
            "command": [round(math.degrees(float(f.command[0])), 3), round(float(f.command[1]), 3)],
            "followers": [[i, *(round(float(v), 4) for v in s)] for i, s in zip(ids, fol)],
            "rho": [round(float(r), 3) for r in rho],
            "min_distance": None if math.isnan(gap) else round(gap, 3),
            "collision": bool(gap < f.reward_cfg.collision_distance),
            "shield": f.shield is not None,
            "shielded": f.shielded,
            "links": _links_text(f.link_cfg),
            "clients": len(self.clients),
            "budget": {
                "step_ms_mean": round(float(steps_ms.mean()), 2),
                "step_ms_max": round(float(steps_ms.max()), 2),
                "budget_ms": round(budget_ms, 1),
                "late_steps": self.late_steps,
            },
        }

    async def _drain(self) -> bool:
        """Apply queued commands; True when the flight was reset."""
        reset = False
        while not self.queue.empty():
            client, cmd = self.queue.get_nowait()
            try:
                self.apply(cmd)
                reset |= cmd.type == "reset"
            except (ConfigError, ValueError) as e:
                if client is not None:
                    await self._error(client, str(e))
        return reset

    async def run(self) -> None:
        """Fly in real time x time_factor and send frames at display_hz, until cancelled."""
        loop = asyncio.get_running_loop()
        tick = 1.0 / self.cfg.display_hz
        f = self.flight

        async def fly() -> tuple[np.ndarray, np.ndarray]:
            before = f.positions().copy(), f.active.numpy().copy()
            await asyncio.to_thread(f.step)
            return before

        (prev, prev_active), started, alpha = await fly(), loop.time(), 0.0
        next_tick = loop.time()
        while True:
            if await self._drain():  # a reset: start the first step again
                (prev, prev_active), started, alpha = await fly(), loop.time(), 0.0
            length = f.world.dt / self.time_factor
            now = loop.time()
            if self.paused:
                started = now - alpha * length  # hold the displayed time
            else:
                alpha = (now - started) / length
            if alpha >= 1.0:
                late = alpha >= 2.0  # the engine fell a whole step behind: count it and catch up
                self.late_steps += int(late)
                started = now if late else started + length
                prev, prev_active = await fly()
                alpha = min(1.0, (loop.time() - started) / length)
            cur = f.positions()  # joins and leaves between steps show at once
            new = ~prev_active & f.active.numpy()
            start = prev.copy()
            start[1:][new] = cur[1:][new]
            a = min(alpha, 1.0)
            self.broadcast(self.frame(_interpolate(start, cur, a), (f.t - 1 + a) * f.world.dt))
            next_tick = max(next_tick + tick, loop.time())  # a fixed rate; no catching up after a stall
            await asyncio.sleep(next_tick - loop.time())

    def start(self) -> None:
        self.task = asyncio.get_running_loop().create_task(self.run())

    async def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task


def _plain(x: Any) -> Any:
    """JSON-safe: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


def create_app(flight: LiveFlight, controllers: tuple[str, ...] = CONTROLLERS) -> Starlette:
    """The station's ASGI app for ``flight``; the engine starts with the app and stops with it."""
    station = Station(flight, controllers)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        station.start()
        yield
        await station.stop()

    async def index(request):
        return FileResponse(str(STATIC / "index.html"))

    async def trajectory(request):
        buf = io.StringIO()
        station.flight.flight().write_csv(buf)
        return Response(
            buf.getvalue(),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="trajectory.csv"'},
        )

    async def summary(request):
        return JSONResponse(
            _plain(station.flight.summary()), headers={"Content-Disposition": 'attachment; filename="summary.json"'}
        )

    app = Starlette(
        routes=[
            Route("/", index),
            Route("/trajectory.csv", trajectory),
            Route("/summary.json", summary),
            WebSocketRoute("/ws", station.serve),
            Mount("/static", StaticFiles(directory=str(STATIC)), name="static"),
        ],
        lifespan=lifespan,
    )
    app.state.station = station
    return app


__all__ = ["Station", "create_app"]
