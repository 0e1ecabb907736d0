"""``fwflock sitl``: a squad of JSBSim X8s that speak MAVLink, for a companion and a ground station.

System id 1 is the leader. With ``SitlConfig.leader = "program"`` (the default) it flies in AUTO the
``fwflock highfi`` program (its roll schedule and random airspeed changes,
:func:`fwflock.highfi.flight.leader_setpoints`); with ``"guided"`` it starts in GUIDED like the
followers, for a person to fly it from a ground station (``fwflock gcs --backend mavlink``, or any
that sends SET_ATTITUDE_TARGET). System ids 2..N+1 are the followers, spawned where ``fwflock
highfi`` spawns them and started in GUIDED, flying straight at their spawn airspeed until commanded
(after GUIDED_TIMEOUT without a SET_ATTITUDE_TARGET they loiter, as ArduPlane does; see
:mod:`fwflock.mavlink.vehicle`). All vehicles step in one loop at JSBSim's rate, ``speedup`` times
real time, from the moment every vehicle's companion endpoint (and, with a guided leader, the
leader's ground-station endpoint) has heard from a client (``SitlConfig.wait``; until then the clock
stands at 0).

Ports: vehicle ``s`` (system id) listens on ``base_port + 2 (s - 1)`` for its companion and on the
next port for a ground station; the client side connects with ``udpout:127.0.0.1:PORT`` and must
send first (a HEARTBEAT). Each endpoint answers every client that has spoken to it, so one
companion process per follower works as well as one ``--swarm`` process. With ``SitlConfig.hub``,
the port after the vehicles' carries them all (:mod:`fwflock.mavlink.hub`, ``endpoints.hub`` in
``vehicles.json``).

Files written to the output folder, before the flight starts:

``vehicles.json``::

    {"vehicles": [{"sysid": 1, "role": "leader", "endpoints":
        {"companion": "udpout:127.0.0.1:14560", "gcs": "udpout:127.0.0.1:14561"}}, ...],
     "signing": false, "speedup": 1.0, "duration": 600.0, "seed": 0,
     "origin": {"lat": 47.0, "lon": 8.0}}

``swarm.toml`` (what ``fwflock follow --swarm`` reads; one table per vehicle, leader first)::

    # fwflock sitl swarm
    signing_key = "/path/to/key"     # only when the vehicles sign; the same 32-byte key file
    origin_lat = 47.0                # the local frame's origin [deg] (fwflock.highfi.uav.LocalFrame)
    origin_lon = 8.0

    [[vehicle]]
    sysid = 1
    role = "leader"                  # "leader" or "follower"
    companion = "udpout:127.0.0.1:14560"
    gcs = "udpout:127.0.0.1:14561"

    [[vehicle]]
    sysid = 2
    role = "follower"
    companion = "udpout:127.0.0.1:14562"
    gcs = "udpout:127.0.0.1:14563"

After the flight: ``trajectory.csv`` (every vehicle at 10 Hz of simulated time: ``t, sysid, x, y,
psi, phi, v, altitude, mode, nav_roll``; x north, y west [m], as :mod:`fwflock.highfi.uav`) and
``summary.json`` (simulated duration, wall time, whether Ctrl-C ended it early, the minimum distance
between any two vehicles and between followers every 0.1 s, ``score``: the flight scored as
``fwflock highfi`` scores one, from the states at each decision step, and each vehicle's final mode
and counters of ignored messages).
"""

from __future__ import annotations

import errno
import itertools
import json
import math
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from fwflock.config import ConfigError, HighFiConfig, ScenarioConfig, SimConfig

SAMPLE_PERIOD = 0.1  # seconds of simulated time between rows of trajectory.csv
LEADERS = ("program", "guided")
"""Who flies the leader (:attr:`SitlConfig.leader`)."""


@dataclass(frozen=True)
class SitlConfig:
    """One ``fwflock sitl`` run."""

    followers: int = 2
    """Followers (system ids 2..N+1), 1..10."""
    speedup: float = 1.0
    """Simulated seconds per real second (> 0)."""
    duration: float = 600.0
    """Simulated flight time [s]."""
    base_port: int = 14560
    """UDP port of vehicle 1's companion endpoint; each vehicle takes two consecutive ports."""
    host: str = "127.0.0.1"
    """Address the vehicles bind (loopback by default)."""
    seed: int = 0
    """Seed of the spawn positions, the leader's speeds and the turbulence."""
    wait: bool = True
    """Hold the clock at 0 until every vehicle's companion endpoint has heard from a client, as
    ArduPilot's SITL waits for its first connection (``--no-wait``: fly at once)."""
    leader: str = "program"
    """Who flies the leader: ``program`` (AUTO, the ``fwflock highfi`` program) or ``guided`` (GUIDED, a
    ground station's SET_ATTITUDE_TARGET; ``--leader``)."""
    hub: bool = False
    """Also offer one endpoint that carries every vehicle (:class:`~fwflock.mavlink.hub.Hub`), on the
    port after the vehicles' own (``--hub``)."""

    def __post_init__(self) -> None:
        if not 1 <= self.followers <= 10:
            raise ConfigError(f"--followers must be in 1..10 (got {self.followers})")
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ConfigError(f"--speedup must be > 0 (got {self.speedup})")
        if self.leader not in LEADERS:
            raise ConfigError(f"--leader must be one of {', '.join(LEADERS)} (got {self.leader!r})")
        if not (math.isfinite(self.duration) and 0 < self.duration <= 86_400):
            raise ConfigError(f"--duration must be in (0, 86400] s (got {self.duration})")
        last = self.base_port + 2 * (self.followers + 1) - 1 + int(self.hub)
        if self.base_port < 1024 or last > 65535:
            raise ConfigError(f"--base-port must leave ports {self.base_port}..{last} within 1024..65535")

    def ports(self, sysid: int) -> tuple[int, int]:
        """(companion, gcs) ports of vehicle ``sysid``."""
        p = self.base_port + 2 * (sysid - 1)
        return p, p + 1

    @property
    def hub_port(self) -> int | None:
        """The hub's port (after every vehicle's own), or None without ``hub``."""
        return self.base_port + 2 * (self.followers + 1) if self.hub else None


def check_ports_free(host: str, ports: list[int]) -> None:
    """A one-line ConfigError for the first port that something else holds (pymavlink binds with
    SO_REUSEADDR, which on Linux would share a UDP port silently)."""
    for port in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((host, port))
        except OSError as e:
            why = "in use" if e.errno == errno.EADDRINUSE else (e.strerror or str(e))
            raise ConfigError(f"--base-port: UDP port {host}:{port} is not free ({why})") from None
        finally:
            s.close()


def free_ports(host: str = "127.0.0.1", span: int = 1) -> int:
    """The first of ``span`` consecutive UDP ports that are free on ``host`` now (each bound, then
    released), for tests and benchmarks that run several loops side by side."""
    for _ in range(50):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind((host, 0))
        base = probe.getsockname()[1]
        probe.close()
        if base + span > 65535:
            continue
        try:
            check_ports_free(host, list(range(base, base + span)))
        except ConfigError:
            continue
        return base
    raise ConfigError(f"no {span} consecutive free UDP ports on {host}")


def _toml_str(s: str) -> str:
    return json.dumps(s)  # a JSON string is a valid TOML basic string


def swarm_toml(rows: list[dict], key_path: str | None, origin: tuple[float, float]) -> str:
    lines = ["# fwflock sitl swarm: the vehicles `fwflock follow --swarm` flies with"]
    if key_path is not None:
        lines.append(f"signing_key = {_toml_str(key_path)}")
    lines += [f"origin_lat = {origin[0]!r}", f"origin_lon = {origin[1]!r}"]
    for r in rows:
        lines += ["", "[[vehicle]]", f"sysid = {r['sysid']}", f"role = {_toml_str(r['role'])}"]
        lines += [f"{k} = {_toml_str(v)}" for k, v in r["endpoints"].items()]
    return "\n".join(lines) + "\n"


def build_squad(cfg: SitlConfig, hf: HighFiConfig, signing_key: bytes | None, sim: SimConfig | None = None):
    """The vehicles (leader first) of a run, bound to their ports, the shared local frame, and the leader's
    setpoints ``[steps, 2]`` (one row per decision step)."""
    from fwflock.highfi.flight import _initial_states, leader_setpoints
    from fwflock.highfi.uav import X8, LocalFrame
    from fwflock.mavlink.hub import Hub
    from fwflock.mavlink.vehicle import SimVehicle, VehicleParams

    sim = sim or SimConfig()
    ports = [p for s in range(1, cfg.followers + 2) for p in cfg.ports(s)]
    check_ports_free(cfg.host, ports + ([cfg.hub_port] if cfg.hub else []))
    init = _initial_states(hf, sim, ScenarioConfig(), cfg.seed)  # [1+N, 6]
    frame = LocalFrame()
    lead_sp = leader_setpoints(hf, sim, math.ceil(cfg.duration / sim.dt) + 1, cfg.seed)  # [steps, 2]
    vehicles = []
    hub = Hub(f"udpin:{cfg.host}:{cfg.hub_port}", signing_key) if cfg.hub else None
    try:
        for i, s in enumerate(init):
            x8 = X8(
                frame, float(s[0]), float(s[1]), float(s[2]), float(s[4]), hf.altitude, hf.jsbsim_rate,
                hf.wind_speed, hf.wind_from, hf.turbulence, seed=cfg.seed * 101 + i, wind_ramp=hf.wind_ramp,
            )  # fmt: skip
            urls: list = [f"udpin:{cfg.host}:{p}" for p in cfg.ports(i + 1)]
            if hub is not None:
                urls.append(hub.port(i + 1))
            params = VehicleParams(airspeed_cruise=float(s[4]) if i else VehicleParams().airspeed_cruise)
            program = i == 0 and cfg.leader == "program"
            v = SimVehicle(x8, i + 1, urls, "AUTO" if program else "GUIDED", params, signing_key)
            if program:
                v.program = lambda t, sp=lead_sp, dt=sim.dt: tuple(map(float, sp[min(int(t / dt), len(sp) - 1)]))
            vehicles.append(v)
    except BaseException:
        for v in vehicles:
            v.close()
        if hub is not None:
            hub.close()
        raise
    return vehicles, frame, lead_sp


def run_sitl(
    cfg: SitlConfig,
    hf: HighFiConfig,
    out: str | Path,
    signing_key: bytes | None = None,
    key_path: str | None = None,
    log=print,
    command: str = "sitl",
) -> dict:
    """Fly the squad for ``cfg.duration`` simulated seconds; write the files of the module docstring."""
    from fwflock.outputs import write_text

    out = Path(out)
    sim = SimConfig()
    vehicles, frame, _ = build_squad(cfg, hf, signing_key, sim)
    try:
        rows = []
        for v in vehicles:
            c, g = cfg.ports(v.sysid)
            role = "leader" if v.sysid == 1 else "follower"
            endpoints = {"companion": f"udpout:{cfg.host}:{c}", "gcs": f"udpout:{cfg.host}:{g}"}
            if cfg.hub:
                endpoints["hub"] = f"udpout:{cfg.host}:{cfg.hub_port}"
            rows.append({"sysid": v.sysid, "role": role, "endpoints": endpoints})
        origin = (math.degrees(frame.lat0), math.degrees(frame.lon0))
        doc = {"vehicles": rows, "signing": signing_key is not None, "speedup": cfg.speedup,
               "duration": cfg.duration, "seed": cfg.seed, "origin": {"lat": origin[0], "lon": origin[1]}}  # fmt: skip
        write_text(out / "vehicles.json", json.dumps(doc, indent=2) + "\n", command)
        write_text(out / "swarm.toml", swarm_toml(rows, key_path, origin), command)
        for r, v in zip(rows, vehicles, strict=True):
            ep = r["endpoints"]
            log(f"vehicle {v.sysid} {r['role']:8s} {v.mode_name:6s} companion {ep['companion']}  gcs {ep['gcs']}")
        if cfg.hub:
            log(f"hub udpout:{cfg.host}:{cfg.hub_port}: every vehicle on one link (SYSID@CONN for fwflock follow)")
        summary = _fly(cfg, vehicles, out, command, sim, log)
    finally:
        for v in vehicles:
            v.close()
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n", command)
    return summary


def _wait_for_clients(vehicles: list, guided_leader: bool, log, hub: bool = False) -> None:
    """Return once every vehicle's companion endpoint (its first) has received a valid message, and
    with a guided leader its ground-station endpoint too. On a hub, a follower's companion counts
    once it has sent a HEARTBEAT there (with its vehicle's system id), and the leader's once any
    has. Meanwhile the clocks stand still, and the vehicles answer what arrives and send a
    HEARTBEAT every second of wall time (so that a station sees them and their modes), but no state."""

    def heard(v, e: int) -> bool:
        if v.endpoints[e].heard:
            return True
        if e != 0 or not hub:
            return False
        on_hub = v.endpoints[-1].conn.hub.companions
        return bool(on_hub) if v is vehicles[0] else v.sysid in on_hub

    waiting = [(v, 0) for v in vehicles] + ([(vehicles[0], 1)] if guided_leader else [])
    waiting = [(v, e) for v, e in waiting if not heard(v, e)]
    companions = [str(v.sysid) for v, e in waiting if e == 0]
    if companions:
        log(f"waiting for a companion on vehicles {', '.join(companions)} "
            "(the clock starts when each has heard from one; --no-wait starts at once)")  # fmt: skip
    if any(e == 1 for _, e in waiting):
        log("waiting for a ground station on the leader's gcs endpoint, to fly it (--leader guided)")
    beat = -math.inf
    while waiting:
        for v in vehicles:
            v.receive()
        if time.monotonic() - beat >= 1.0:
            beat = time.monotonic()
            for v in vehicles:
                for ep in v.endpoints:
                    v.send(ep.conn, "HEARTBEAT")
        waiting = [(v, e) for v, e in waiting if not heard(v, e)]
        time.sleep(0.01)


def _fly(cfg: SitlConfig, vehicles: list, out: Path, command: str, sim: SimConfig, log=print) -> dict:
    from fwflock.outputs import write_text

    dt = vehicles[0].x8.fdm.get_delta_t()
    steps = round(cfg.duration / dt)
    every = max(1, round(SAMPLE_PERIOD / dt))
    lines = ["t,sysid,x,y,psi,phi,v,altitude,mode,nav_roll"]
    t0 = time.perf_counter()
    closest = {"all": math.inf, "followers": math.inf}  # [m]
    samples: list = []  # at each decision step: every vehicle's state, and the leader's setpoints
    per_decision = max(1, round(sim.dt / dt))
    interrupted = False
    try:
        if cfg.wait:
            _wait_for_clients(vehicles, cfg.leader == "guided", log, cfg.hub)
        t0 = time.perf_counter()
        _loop(cfg, vehicles, steps, every, dt, lines, t0, closest, samples, per_decision)
    except KeyboardInterrupt:  # Ctrl-C ends a flight early; what was flown is still written
        interrupted = True
    wall = time.perf_counter() - t0
    flown = vehicles[0].time
    write_text(out / "trajectory.csv", "\n".join(lines) + "\n", command)
    return {
        "duration": flown,
        "interrupted": interrupted,
        "wall_s": wall,
        "speedup_achieved": flown / wall if wall > 0 else math.inf,
        "min_distance": closest["all"] if math.isfinite(closest["all"]) else None,
        "min_follower_distance": closest["followers"] if math.isfinite(closest["followers"]) else None,
        "score": _score(samples),
        "vehicles": {str(v.sysid): {"mode": v.mode_name, "counts": dict(v.counts)} for v in vehicles},
    }


def _score(samples: list) -> dict | None:
    """The flight scored as ``fwflock highfi`` scores one (:func:`fwflock.highfi.flight.score_flight`,
    :func:`fwflock.eval.squad.flight_summary`: the states and the leader's setpoints once per decision
    step); None if too short."""
    import numpy as np

    from fwflock.eval.squad import flight_summary
    from fwflock.highfi.flight import score_flight

    if len(samples) < 2:
        return None
    states, leader = zip(*samples, strict=True)
    return flight_summary(score_flight(np.array(states)[..., :5], np.array(leader)))


def _loop(
    cfg: SitlConfig, vehicles: list, steps: int, every: int, dt: float, lines: list, t0: float, closest: dict,
    samples: list, per_decision: int,
):  # fmt: skip
    """Step every vehicle ``steps`` times, paced to ``cfg.speedup``, sampling rows into ``lines``, the
    closest approaches into ``closest`` and every vehicle's state once per decision step into ``samples``."""
    for k in range(steps + 1):
        if k % per_decision == 0 or k % every == 0:
            states = [v.x8.state() for v in vehicles]
        if k % per_decision == 0:
            samples.append((states, vehicles[0].setpoints()))
        if k % every == 0:
            for v, s in zip(vehicles, states, strict=True):
                lines.append(
                    f"{v.time:.2f},{v.sysid},{s[0]:.3f},{s[1]:.3f},{s[2]:.5f},{s[3]:.5f},{s[4]:.3f},"
                    f"{v.x8.altitude:.2f},{v.mode_name},{v.nav_roll:.5f}"
                )
            for (i, a), (_, b) in itertools.combinations(enumerate(states), 2):
                d = math.hypot(a[0] - b[0], a[1] - b[1])
                closest["all"] = min(closest["all"], d)
                if i > 0:
                    closest["followers"] = min(closest["followers"], d)
        if k == steps:
            break
        for v in vehicles:  # a handful of vehicles, each its own JSBSim: no batch dimension to vectorise
            v.step()
        ahead = (k + 1) * dt / cfg.speedup - (time.perf_counter() - t0)
        if ahead > 0:
            time.sleep(ahead)


__all__ = ["SitlConfig", "build_squad", "check_ports_free", "free_ports", "run_sitl", "swarm_toml"]
