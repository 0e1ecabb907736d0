"""``fwflock gcs``: the ground control station's ASGI app (Starlette; uvicorn runs it, see
:mod:`fwflock.gcs.uvicorn_host`).

``GET /`` serves the page (static files in the package, no build step), ``/ws`` is the one WebSocket
(protocol in docs/gcs.md), and ``/trajectory.csv`` and ``/summary.json`` download the flight. Every
route sits behind :class:`~fwflock.gcs.access.AccessMiddleware` (token, Host, Origin, headers).

Two tasks run the station:

- **The engine** owns the :class:`~fwflock.gcs.live.LiveFlight`. It flies a decision step whenever
  the simulated clock (wall time x time factor) reaches the next step, in its own worker thread, and
  applies the queued commands between steps (several resets in one batch are one reset). After a
  stall it flies the missed steps back to back, up to ``GcsConfig.max_catch_up_steps``; beyond that
  it drops the lost time, counts it and tells every page. After each step or command it publishes
  an immutable :class:`View`.
- **The framer** sends every page the published view ``display_hz`` times a second, interpolated to
  the current simulated time, so that nothing the engine does (a reset, a slow step) costs the pages
  frames. It also watches the stick: with nobody holding it, or the holder's page silent, for
  ``GcsConfig.stick_timeout`` seconds, the leader gets the safe command (wings level, mid airspeed).

Downloads are built in threads from a snapshot of the record taken under the flight's lock, so they
neither block the event loop nor race the engine. One page holds the stick; the others watch, and
every change of holder is announced to every page.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import resources
from types import SimpleNamespace
from typing import Any

import anyio
import numpy as np
from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.responses import FileResponse, JSONResponse, StreamingResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from fwflock.config import TIME_FACTORS, ConfigError
from fwflock.gcs.access import Access, AccessMiddleware
from fwflock.gcs.live import CONTROLLERS, LiveFlight
from fwflock.gcs.protocol import CommandParser

STATIC = resources.files("fwflock.gcs") / "static"
FAILSAFE = SimpleNamespace(type="failsafe")
"""The engine's own command: wings level at mid airspeed (the lost-link fallback)."""
CLOCK_COMMANDS = ("pause", "time_factor")
"""Commands that change the station's clock only; the others change the flight."""


class TokenBucket:
    """``rate`` messages per second sustained, ``burst`` at once."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, burst
        self.tokens, self.at = float(burst), time.monotonic()

    def refill(self) -> float:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate)
        self.at = now
        return self.tokens

    def take(self) -> bool:
        if self.refill() < 1.0:
            return False
        self.tokens -= 1.0
        return True


@dataclass(eq=False)
class Client:
    ws: WebSocket
    id: int
    address: str
    bucket: TokenBucket
    last_seen: float = field(default_factory=time.monotonic)
    """Wall-clock time of this page's last message (or of its connection)."""
    outbox: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(maxsize=4))


class Clock:
    """Simulated seconds against the wall clock: ``base_sim + (wall - base_wall) * factor`` while running."""

    def __init__(self, factor: float) -> None:
        self.factor, self.paused = factor, False
        self.base_sim, self.base_wall = 0.0, time.monotonic()

    def now(self) -> float:
        if self.paused:
            return self.base_sim
        return self.base_sim + (time.monotonic() - self.base_wall) * self.factor

    def rebase(self, sim: float) -> None:
        self.base_sim, self.base_wall = sim, time.monotonic()

    def set_factor(self, factor: float) -> None:
        self.rebase(self.now())
        self.factor = factor

    def pause(self, paused: bool, at_most: float) -> None:
        """Hold the clock (at no later than ``at_most``, the last step flown) or let it run again."""
        if paused and not self.paused:
            self.base_sim = min(self.now(), at_most)
        elif not paused and self.paused:
            self.base_wall = time.monotonic()
        self.paused = paused


@dataclass(frozen=True)
class View:
    """What the pages are shown, published by the engine after every step and every command."""

    prev: np.ndarray  # [1+N, 5] (x, y, psi, phi, v) at step - 1; followers that joined since: as in cur
    cur: np.ndarray  # [1+N, 5] at step, with joins and leaves since
    ids: list[int]
    step: int
    command: list[float]  # the operator's [roll deg, airspeed m/s]
    controller: str
    controller_name: str
    shield: bool
    shielded: list[int]
    links: str | None
    step_ms_mean: float
    step_ms_max: float


def _interpolate(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    """States between two steps: positions and speeds linearly, headings the short way round."""
    out = a + alpha * (b - a)
    dpsi = (b[:, 2] - a[:, 2] + math.pi) % (2 * math.pi) - math.pi
    out[:, 2] = (a[:, 2] + alpha * dpsi + math.pi) % (2 * math.pi) - math.pi
    return out


class Station:
    """The flight, its pages, the engine that flies it in real time and the framer that shows it."""

    def __init__(self, flight: LiveFlight, controllers: tuple[str, ...] = CONTROLLERS) -> None:
        self.flight, self.cfg = flight, flight.cfg
        self.dt = flight.world.dt
        self.controllers = tuple(dict.fromkeys((flight.checkpoint, *controllers)))
        self.parser = CommandParser(flight.world, self.cfg.max_followers, self.controllers)
        self.clients: list[Client] = []
        self.holder: Client | None = None
        self.unheld_since = time.monotonic()
        self.failsafe: str | None = None  # why the failsafe command is in force, or None
        self.addresses: dict[str, TokenBucket] = {}  # the rate limit of each client address
        self.queue: asyncio.Queue[tuple[Client | None, Any]] = asyncio.Queue()
        self.wake = asyncio.Event()
        self.clock = Clock(self.cfg.time_factor)
        self.next_id = 0
        self.late_steps = 0  # steps flown a whole step or more after their time
        self.dropped_s = 0.0  # simulated seconds dropped after stalls longer than max_catch_up_steps
        self.rate_limited = 0  # messages refused by a rate limit
        self.view: View | None = None
        self._before: tuple[int, np.ndarray, np.ndarray] | None = None  # (step, states, active) before the last step
        self.engine_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fwflock-engine")
        self.downloads = asyncio.Semaphore(2)  # summaries built at once
        self.tasks: list[asyncio.Task] = []

    @property
    def paused(self) -> bool:
        return self.clock.paused

    @property
    def time_factor(self) -> float:
        return self.clock.factor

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
            "stick_timeout": self.cfg.stick_timeout,
            "limits": {
                "max_message_bytes": self.cfg.max_message_bytes,
                "max_messages_per_s": self.cfg.max_messages_per_s,
                "message_burst": self.cfg.message_burst,
                "max_clients": self.cfg.max_clients,
            },
        }

    def _address_bucket(self, address: str) -> TokenBucket:
        if address not in self.addresses:
            if len(self.addresses) >= 1024:  # forget addresses whose budget is whole again
                for a in [a for a, b in self.addresses.items() if b.refill() >= b.burst]:
                    del self.addresses[a]
            self.addresses[address] = TokenBucket(self.cfg.max_messages_per_s, self.cfg.message_burst)
        return self.addresses[address]

    async def serve(self, ws: WebSocket) -> None:
        address = ws.client.host if ws.client else "?"
        if not self._address_bucket(address).take():  # a handshake costs a message: no reconnect floods
            self.rate_limited += 1
            await ws.close(code=1008, reason="message rate limit of this address")
            return
        await ws.accept()
        if len(self.clients) >= self.cfg.max_clients:  # the idlest watcher makes room (max_clients >= 2)
            idlest = min((c for c in self.clients if c is not self.holder), key=lambda c: c.last_seen)
            self._drop(idlest)
            await self._error(
                idlest, f"at most {self.cfg.max_clients} pages at once: a newer page took this one's place"
            )
            with contextlib.suppress(Exception):
                await idlest.ws.close(code=1013, reason="replaced by a newer page")
        client = Client(ws, self.next_id, address, TokenBucket(self.cfg.max_messages_per_s, self.cfg.message_burst))
        self.next_id += 1
        alone = self.holder is None and not self.clients  # the first page holds the stick
        hello = {**self.hello(client), **({"holder": client.id} if alone else {})}
        sender = None
        try:
            await ws.send_json(hello)
            self.clients.append(client)
            if alone:
                self._hand_stick(client, f"page {client.id}, the only page, took the stick")
            sender = asyncio.create_task(self._send_loop(client))
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                client.last_seen = time.monotonic()
                if not client.bucket.take():
                    self.rate_limited += 1
                    await self._error(client, f"more than {self.cfg.max_messages_per_s:g} messages/s: closing")
                    await ws.close(code=1008, reason="message rate limit")
                    break
                if not self._address_bucket(address).take():
                    self.rate_limited += 1
                    await self._error(
                        client, f"more than {self.cfg.max_messages_per_s:g} messages/s from {address}: message dropped"
                    )
                    continue
                await self._handle(client, msg)
        except (WebSocketDisconnect, RuntimeError):
            pass  # the page went away mid-send
        finally:
            if sender is not None:
                sender.cancel()
            self._drop(client)

    def _drop(self, client: Client) -> None:
        if client in self.clients:
            self.clients.remove(client)
        if self.holder is client:  # nobody holds the stick now; the failsafe follows after the timeout
            self._hand_stick(None, f"page {client.id} holding the stick went away")

    def _hand_stick(self, client: Client | None, reason: str) -> None:
        """Give the stick to ``client`` (None: nobody) and tell every page."""
        previous = self.holder
        self.holder = client
        if client is None:
            self.unheld_since = time.monotonic()
        self.broadcast({
            "type": "stick",
            "holder": client.id if client else None,
            "previous": previous.id if previous else None,
            "reason": reason,
        })  # fmt: skip

    def _holder_silent(self, now: float) -> bool:
        return self.holder is not None and now - self.holder.last_seen > self.cfg.stick_timeout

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
        if cmd.type == "heartbeat":
            return  # last_seen is updated
        if cmd.type == "take_control":
            await self._take(client, cmd.force)
            return
        if client is not self.holder:
            who = f"page {self.holder.id} holds the stick" if self.holder else "nobody holds the stick: take control"
            await self._error(client, f"page {client.id} is watching; {who}")
            return
        if cmd.type == "release":
            self._hand_stick(None, f"page {client.id} released the stick")
            return
        if cmd.type in CLOCK_COMMANDS and self.flight.clock_fixed is not None:
            await self._error(client, self.flight.clock_fixed)
            return
        await self.queue.put((client, cmd))
        self.wake.set()

    async def _take(self, client: Client, force: bool) -> None:
        holder = self.holder
        if holder is client:
            return
        if holder is None:
            self._hand_stick(client, f"page {client.id} took the stick")
        elif self._holder_silent(time.monotonic()):
            self._hand_stick(client, f"page {client.id} took the stick from page {holder.id}, silent")
        elif force:
            self._hand_stick(client, f"page {client.id} forced the stick from page {holder.id}")
        else:
            await self._error(
                client, f"page {holder.id} holds the stick: it must release it, or send take_control with force"
            )

    async def _send_loop(self, client: Client) -> None:
        """Frames to one page; a slow page skips frames instead of holding the others up."""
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

    # --- the engine --------------------------------------------------------------------------
    def _apply(self, cmd: Any) -> None:
        """One validated command that changes the flight (in the engine's thread, between steps)."""
        f, kind = self.flight, cmd.type
        if kind == "setpoint":
            f.set_command(None if cmd.roll_deg is None else math.radians(cmd.roll_deg), cmd.airspeed)
        elif kind == "level":
            f.set_command(roll=0.0)
        elif kind == "failsafe":
            f.set_command(0.0, 0.5 * (f.world.v_min + f.world.v_max))
        elif kind == "join":
            f.join()
        elif kind == "leave":
            f.leave(cmd.id)
        elif kind == "reset":
            f.reset()
        elif kind == "controller":
            f.set_controller(cmd.name)

    def _apply_all(self, batch: list[tuple[Client | None, Any]]) -> list[tuple[Client, str]]:
        errors = []
        for client, cmd in batch:
            try:
                self._apply(cmd)
            except (ConfigError, ValueError) as e:
                if client is not None:
                    errors.append((client, str(e)))
        return errors

    def _step(self) -> None:
        f = self.flight
        self._before = (f.t, f.positions().copy(), f.active.numpy().copy())
        f.step()

    async def _in_engine(self, fn, *args) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.engine_thread, fn, *args)

    def publish(self) -> None:
        """A new :class:`View` of the flight (the engine's thread is idle when this runs)."""
        f = self.flight
        cur, active = f.positions().copy(), f.active.numpy().copy()
        prev = cur.copy()
        if self._before is not None and self._before[0] == f.t - 1:
            prev = self._before[1].copy()
            fresh = active & ~self._before[2]  # joined since the step before: drawn where they are
            prev[1:][fresh] = cur[1:][fresh]
        steps_ms = 1000.0 * np.array(f.step_s[-50:]) if f.step_s else np.zeros(1)
        self.view = View(
            prev=prev, cur=cur, ids=f.ids(), step=f.t,
            command=[round(math.degrees(float(f.command[0])), 3), round(float(f.command[1]), 3)],
            controller=f.checkpoint, controller_name=f.controller, shield=f.shield is not None,
            shielded=list(f.shielded), links=f.links_text(),
            step_ms_mean=float(steps_ms.mean()), step_ms_max=float(steps_ms.max()),
        )  # fmt: skip

    async def _apply_queued(self) -> None:
        batch = []
        while not self.queue.empty():
            batch.append(self.queue.get_nowait())
        if not batch:
            return
        last_reset = max((i for i, (_, c) in enumerate(batch) if c.type == "reset"), default=-1)
        batch = [(cl, c) for i, (cl, c) in enumerate(batch) if c.type != "reset" or i == last_reset]
        for _, cmd in batch:  # the clock's own commands, here on the event loop
            if cmd.type == "pause":
                self.clock.pause(cmd.paused, self.flight.t * self.dt)
            elif cmd.type == "time_factor":
                self.clock.set_factor(float(cmd.value))
        todo = [(cl, c) for cl, c in batch if c.type not in CLOCK_COMMANDS]
        if todo:
            for client, message in await self._in_engine(self._apply_all, todo):
                await self._error(client, message)
        if last_reset >= 0:
            self._before = None
            self.clock.rebase(0.0)
        self.publish()

    async def engine(self) -> None:
        """Fly in real time x time factor until cancelled: step when the clock reaches the next step."""
        f, dt = self.flight, self.dt
        self.clock.rebase(f.t * dt)
        while True:
            await self._apply_queued()
            sim = self.clock.now()
            if not self.clock.paused and sim >= f.t * dt:
                behind = sim - f.t * dt
                if behind > self.cfg.max_catch_up_steps * dt:  # too far behind to make up: say so
                    self.dropped_s += behind
                    self.clock.rebase(f.t * dt)
                elif behind >= dt:
                    self.late_steps += 1
                await self._in_engine(self._step)
                self.publish()
                continue
            wait = 1.0 if self.clock.paused else (f.t * dt - sim) / self.clock.factor
            self.wake.clear()
            if self.queue.empty():
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self.wake.wait(), timeout=min(max(wait, 0.0), 1.0))

    # --- the framer --------------------------------------------------------------------------
    def _watch_stick(self) -> None:
        """The failsafe: the safe command once the stick is unheld, or its holder silent, for too long."""
        now, timeout = time.monotonic(), self.cfg.stick_timeout
        reason = None
        if self.holder is None and now - self.unheld_since > timeout:
            reason = f"nobody holds the stick: wings level at mid airspeed after {timeout:g} s"
        elif self._holder_silent(now):
            reason = f"page {self.holder.id} holding the stick is silent: wings level at mid airspeed"
        if reason is not None and self.failsafe is None:
            self.queue.put_nowait((None, FAILSAFE))
            self.wake.set()
        self.failsafe = reason

    def frame(self) -> dict[str, Any]:
        v, dt = self.view, self.dt
        sim = self.clock.now()
        alpha = min(1.0, max(0.0, (sim - (v.step - 1) * dt) / dt)) if v.step > 0 else 1.0
        states = _interpolate(v.prev, v.cur, alpha)
        lead, fol = states[0], states[1:][v.ids]
        rho = np.hypot(fol[:, 0] - lead[0], fol[:, 1] - lead[1]) if v.ids else np.zeros(0)
        gap = math.nan
        if len(v.ids) > 1:
            d = np.hypot(fol[:, None, 0] - fol[None, :, 0], fol[:, None, 1] - fol[None, :, 1])
            gap = float(d[np.triu_indices(len(v.ids), 1)].min())
        behind = 0.0 if self.clock.paused else max(0.0, sim - v.step * dt)
        return {
            "type": "state",
            "t": round((v.step - 1 + alpha) * dt if v.step > 0 else 0.0, 3),
            "step": v.step,
            "paused": self.clock.paused,
            "time_factor": self.clock.factor,
            "controller": v.controller,
            "controller_name": v.controller_name,
            "holder": self.holder.id if self.holder else None,
            "failsafe": self.failsafe,
            "leader": [round(float(x), 4) for x in lead],
            "command": v.command,
            "followers": [[i, *(round(float(x), 4) for x in s)] for i, s in zip(v.ids, fol)],
            "rho": [round(float(r), 3) for r in rho],
            "min_distance": None if math.isnan(gap) else round(gap, 3),
            "collision": bool(gap < self.flight.reward_cfg.collision_distance),
            "shield": v.shield,
            "shielded": v.shielded,
            "links": v.links,
            "clients": len(self.clients),
            "budget": {
                "step_ms_mean": round(v.step_ms_mean, 2),
                "step_ms_max": round(v.step_ms_max, 2),
                "budget_ms": round(1000.0 * dt / self.clock.factor, 1),
                "late_steps": self.late_steps,
                "behind_s": round(behind, 2),
                "dropped_s": round(self.dropped_s, 2),
            },
        }

    async def framer(self) -> None:
        """Send every page a frame ``display_hz`` times a second, until cancelled."""
        loop = asyncio.get_running_loop()
        tick = 1.0 / self.cfg.display_hz
        next_tick = loop.time()
        while True:
            self._watch_stick()
            if self.view is not None:
                self.broadcast(self.frame())
            next_tick = max(next_tick + tick, loop.time())  # a fixed rate; no bursts after a stall
            await asyncio.sleep(next_tick - loop.time())

    def start(self) -> None:
        loop = asyncio.get_running_loop()
        self.publish()
        self.tasks = [loop.create_task(self.engine()), loop.create_task(self.framer())]

    async def stop(self) -> None:
        """Stop both tasks, then end the recorded flight on disk."""
        for task in self.tasks:
            task.cancel()
        for task in self.tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await self._in_engine(self.flight.finish)
        self.engine_thread.shutdown(wait=True)


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


def create_app(flight: LiveFlight, *, access: Access, controllers: tuple[str, ...] = CONTROLLERS) -> Starlette:
    """The station's ASGI app for ``flight``, behind ``access``; the engine starts and stops with the app."""
    station = Station(flight, controllers)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        station.start()
        yield
        await station.stop()

    async def index(request):
        return FileResponse(str(STATIC / "index.html"))

    def csv_bytes():
        for chunk in station.flight.csv_chunks():  # next() runs in a worker thread
            yield chunk.encode()

    async def trajectory(request):
        return StreamingResponse(csv_bytes(), media_type="text/csv", headers=_attachment("trajectory.csv"))

    async def summary(request):
        async with station.downloads:
            doc = await anyio.to_thread.run_sync(station.flight.summary)
        return JSONResponse(doc, headers=_attachment("summary.json"))

    app = Starlette(
        routes=[
            Route("/", index),
            Route("/trajectory.csv", trajectory),
            Route("/summary.json", summary),
            WebSocketRoute("/ws", station.serve),
            Mount("/static", StaticFiles(directory=str(STATIC)), name="static"),
        ],
        middleware=[Middleware(AccessMiddleware, access=access)],
        lifespan=lifespan,
    )
    app.state.station = station
    return app


__all__ = ["Clock", "Station", "TokenBucket", "View", "create_app"]
