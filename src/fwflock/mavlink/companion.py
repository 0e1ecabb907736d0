"""The follower companion (``fwflock follow``): a trained policy flies ArduPlane followers in GUIDED.

One process per follower, decentralized as in the paper (or, with ``--swarm``, every follower of a
swarm file from one process, each still deciding from its own view). Over MAVLink 2 (pymavlink,
``ardupilotmega`` dialect) it reads every vehicle's telemetry and, once per decision step
(``SimConfig.dt``) on the leader's clock (``time_boot_ms``, so a simulated speedup works), builds
each follower's observation (eqs. 2-3) with :func:`fwflock.mdp.observation.observe`, runs the policy
(:func:`fwflock.eval.follower.decide_each`), optionally through the shield, turns the action into
roll and airspeed setpoints (eqs. 4-5, :func:`fwflock.sim.kinematics.action_to_setpoint`) and sends
them to the follower's autopilot. Altitude stays with the autopilot. The followers of one process
decide in one batch, each from its own view; ``decisions.csv`` records each command's latency, from
reading the leader's newest telemetry to sending the roll command.

=====================  ===================================================  ==========================
Read (each vehicle)    use                                                  rate
=====================  ===================================================  ==========================
HEARTBEAT              type must be MAV_TYPE_FIXED_WING; custom_mode: mode  as sent (1 Hz)
GLOBAL_POSITION_INT    lat/lon 1e-7 deg -> :class:`LocalFrame` x, y          as sent
ATTITUDE               roll phi; yaw -> psi = -yaw; time_boot_ms: clock      as sent
VFR_HUD                airspeed v                                           as sent
NAV_CONTROLLER_OUTPUT  leader: nav_roll (phi_d^l), airspeed + aspd_error     as sent
                       (v_d^l)
COMMAND_ACK            DO_CHANGE_SPEED / DO_SET_MODE answered               as sent
=====================  ===================================================  ==========================

=====================  ===================================================  ==========================
Sent (each follower)   content                                              rate
=====================  ===================================================  ==========================
HEARTBEAT              MAV_TYPE_ONBOARD_CONTROLLER, on every link           1 Hz wall clock
SET_ATTITUDE_TARGET    q = (roll phi_d, pitch 0, yaw 0), type_mask           once per decision, GUIDED
                       :data:`~fwflock.mavlink.link.ATTITUDE_MASK`          only
COMMAND_LONG           MAV_CMD_DO_CHANGE_SPEED (param1 0 airspeed, param2   when v_d changes by
                       v_d m/s), acknowledged, retried                      >= ``speed_step``, GUIDED
COMMAND_LONG           MAV_CMD_DO_SET_MODE GUIDED, with ``--take-guided``   once at start
=====================  ===================================================  ==========================

Leader setpoints. The policy was trained with ``SimConfig.leader_setpoint_obs = "coming"``: s_6^e
and s_9^e are the setpoints the leader flies over the coming step. Over MAVLink the follower sees
the leader's NAV_CONTROLLER_OUTPUT.nav_roll, the roll its controller flies to *now*, and the
airspeed target VFR_HUD.airspeed + NAV_CONTROLLER_OUTPUT.aspd_error. ArduPlane sends aspd_error as
``plane.airspeed_error * 100`` (target minus measured airspeed in cm/s, though the message says m/s;
"incorrect units; see PR#7933" in ``GCS_MAVLINK_Plane::send_nav_controller_output``), so it is read
with ``FollowConfig.aspd_error_scale`` = 0.01 m/s per unit. For a leader holding a setpoint that is the coming one; a
change reaches the followers once the leader's controller took it, within one telemetry period
(0.1 s at ``stream_hz``), not the whole step of the ``"flown"`` convention
(``experiments/setpoint_convention.py`` measures what a whole step would cost). Until the leader's
first NAV_CONTROLLER_OUTPUT its current roll and airspeed stand in.

Failsafes (:class:`FollowConfig`): the leader's telemetry older than ``leader_timeout`` (wall
clock) stops all commands (ArduPlane's GUIDED_TIMEOUT then flies the guided loiter); a peer older
than ``peer_timeout`` (wall clock or leader clock, whichever is larger) is dropped, and until then
is dead-reckoned as :mod:`fwflock.safety.links` does (eq. 1 without disturbance, roll and airspeed
held, one decision step at a time); a follower's own telemetry older than ``self_timeout`` stops
commanding it; every link silent for ``end_timeout`` ends the run. A follower not in GUIDED is never
commanded. Impossible values (NaN, INT32_MAX latitude, out of range) drop the message and are
counted. Nothing here arms, takes off, lands or sets a mode, except ``take_guided``.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from fwflock.config import ConfigError, ShieldConfig, SimConfig
from fwflock.eval.follower import decide_each
from fwflock.eval.rollout import CSV_HEADER, csv_step
from fwflock.highfi.uav import LocalFrame
from fwflock.mavlink.link import (
    GUIDED,
    Channel,
    VehicleLink,
    VehicleSpec,
    drift,
    local_state,
    open_links,
)
from fwflock.mdp.observation import Observation, observe
from fwflock.safety.links import MAX_RECKONING
from fwflock.safety.shield import Shield, relative_drift
from fwflock.sim.kinematics import PSI, FixedWingKinematics, action_bounds, action_to_setpoint


@dataclass(frozen=True)
class FollowConfig:
    """The companion's timeouts and command rules (flags of ``fwflock follow``)."""

    leader_timeout: float = 3.0
    """Leader telemetry older than this stops all commands [s] (``--leader-timeout``)."""
    peer_timeout: float = 5.0
    """A peer older than this is dropped; until then it is dead-reckoned [s] (``--peer-timeout``)."""
    self_timeout: float = 3.0
    """A follower's own telemetry older than this stops commanding it [s] (``--self-timeout``)."""
    end_timeout: float = 10.0
    """Every link silent this long ends the run [s] (``--end-timeout``)."""
    ack_timeout: float = 0.5
    """Wall time to wait for a COMMAND_ACK before resending [s]."""
    ack_tries: int = 3
    """Sends of one command before giving up on its COMMAND_ACK."""
    speed_step: float = 0.1
    """A new airspeed setpoint closer than this to the last one sent is not sent [m/s]."""
    stream_hz: float = 10.0
    """Rate [Hz] the companion asks each vehicle for its state messages (GLOBAL_POSITION_INT, ATTITUDE,
    VFR_HUD, NAV_CONTROLLER_OUTPUT) with MAV_CMD_SET_MESSAGE_INTERVAL, as ground stations do; at
    ArduPlane's default of 1 Hz a state is up to a second old when a follower decides (0: leave the
    vehicle's rates)."""
    aspd_error_scale: float = 0.01
    """m/s per unit of NAV_CONTROLLER_OUTPUT.aspd_error: ArduPlane sends cm/s (see the module docstring);
    1.0 for a vehicle that sends m/s as the message definition says."""

    def __post_init__(self) -> None:
        for name in ("leader_timeout", "peer_timeout", "self_timeout", "end_timeout", "ack_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                flag = name.replace("_", "-")
                raise ConfigError(f"FollowConfig.{name} (--{flag}) must be a finite number > 0 s (got {value})")
        if self.ack_tries < 1:
            raise ConfigError(f"FollowConfig.ack_tries must be >= 1 (got {self.ack_tries})")
        if not self.speed_step >= 0:
            raise ConfigError(f"FollowConfig.speed_step must be >= 0 m/s (got {self.speed_step})")
        if not (math.isfinite(self.stream_hz) and 0 <= self.stream_hz <= 50):
            raise ConfigError(f"FollowConfig.stream_hz (--stream-hz) must be in [0, 50] Hz (got {self.stream_hz})")
        if not (math.isfinite(self.aspd_error_scale) and self.aspd_error_scale > 0):
            raise ConfigError(f"FollowConfig.aspd_error_scale must be > 0 (got {self.aspd_error_scale})")


def read_swarm(path: str | Path) -> tuple[list[VehicleSpec], str | None]:
    """The vehicles of a swarm file and its signing key file, if any.

    The format ``fwflock sitl`` writes (:mod:`fwflock.mavlink.sitl`): ``[[vehicle]]`` tables with
    ``sysid``, ``role`` ("leader" or "follower") and ``companion`` (the connection string), and an
    optional top-level ``signing_key`` (a path). Other keys (``gcs``, ``origin_lat``) are ignored:
    the local frame's origin is the leader's first fix.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise ConfigError("--swarm needs Python 3.11 (tomllib) or the tomli package") from None
    try:
        doc = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise ConfigError(f"--swarm {path}: cannot read it ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"--swarm {path}: not TOML ({e})") from None
    rows = doc.get("vehicle")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"--swarm {path}: no [[vehicle]] tables")
    specs = []
    for k, row in enumerate(rows):
        role, conn, sysid = row.get("role"), row.get("companion"), row.get("sysid")
        if role not in ("leader", "follower") or not isinstance(conn, str) or not isinstance(sysid, int):
            raise ConfigError(
                f"--swarm {path}: vehicle {k + 1} needs sysid (int), role (leader or follower) and companion "
                f"(a connection string); got {row}"
            )
        specs.append(VehicleSpec(conn, role, sysid, f"{role} {sysid}"))
    if sum(s.role == "leader" for s in specs) != 1 or not any(s.role == "follower" for s in specs):
        raise ConfigError(f"--swarm {path}: needs exactly one leader and at least one follower")
    key = doc.get("signing_key")
    if key is not None and not isinstance(key, str):
        raise ConfigError(f"--swarm {path}: signing_key must be a path (got {key!r})")
    return specs, key


def _row(obs: Observation, k: int) -> Observation:
    """Batch row ``k`` of ``obs`` as a batch of one."""
    return Observation(obs.s_e[k : k + 1], obs.s_o[k : k + 1], obs.s_o_mask[k : k + 1], obs.ego_mask[k : k + 1])


class Companion:
    """Flies the ``follower`` vehicles of ``specs`` behind the ``leader``, with ``peer`` vehicles observed.

    Args:
        specs: every vehicle to listen to (exactly one leader; followers flown here; peers only read).
        actor: a follower actor from :func:`fwflock.eval.follower.follower_actor`.
        sim: the config the actor was trained with (dt, bounds, action box).
        out: the folder for ``trajectory.csv``, ``decisions.csv`` and ``follow.tlog``.
        shield: the separation shield's config, or None.
        cfg: timeouts and command rules.
        key: a 32-byte MAVLink 2 signing key, or None.
        take_guided: ask each follower once, at start, to switch to GUIDED.
    """

    def __init__(
        self,
        specs: list[VehicleSpec],
        actor: Callable,
        sim: SimConfig,
        out: str | Path,
        shield: ShieldConfig | None = None,
        cfg: FollowConfig | None = None,
        key: bytes | None = None,
        take_guided: bool = False,
    ) -> None:
        self.cfg, self.sim, self.actor = cfg or FollowConfig(), sim, actor
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.tlog = open(self.out / "follow.tlog", "wb")  # noqa: SIM115 - the run's logs stay open until close()
        self.channels: list[Channel] = []
        self.links: list[VehicleLink] = []
        try:
            self.channels, self.links = open_links(specs, key, self.tlog)
        except ConfigError:
            self.close()
            raise
        self.leader = next(link for link in self.links if link.spec.role == "leader")
        self.fleet = [link for link in self.links if link.spec.role != "leader"]  # every follower slot
        self.flown = [link for link in self.fleet if link.spec.role == "follower"]
        self.guard = Shield.build(sim, shield) if shield is not None else None
        self.high = torch.tensor(action_bounds(sim))
        self.kinematics = FixedWingKinematics(sim)
        self.take_guided = take_guided
        self.frame: LocalFrame | None = None
        self.clock_ms: int | None = None  # the leader's latest time_boot_ms
        self.next_ms: int | None = None
        self.step = 0
        self.leader_setpoint: tuple[float, float] | None = None  # (phi_d^l [rad], v_d^l [m/s]) last shown
        self.leader_read_at = 0.0  # perf_counter() when the leader's latest state message was read
        self.latencies: list[float] = []  # [s] from that message read to each roll command sent
        self.sent_speed: dict[int, float] = {}
        self.pending: dict[tuple[int, int], list] = {}  # (link, command) -> [params, sent at, tries]
        self.acked: Counter = Counter()
        self.commands: Counter = Counter()
        self.asked_guided: set[int] = set()
        self.last_beat = 0.0
        self.started = time.monotonic()
        self.csv = open(self.out / "trajectory.csv", "w", newline="")  # noqa: SIM115
        self.csv.write(CSV_HEADER)
        self.decisions = open(self.out / "decisions.csv", "w", newline="")  # noqa: SIM115
        self.decisions.write(
            "step,time_boot_ms,uav,sysid,mode,commanded,phi_d,v_d,shielded,leader_phi_d,leader_v_d,latency_ms\r\n"
        )

    def now(self) -> float:
        """The leader clock [s] (0 before its first timestamped message)."""
        return (self.clock_ms or 0) / 1000.0

    # --- receiving -------------------------------------------------------------------------
    def _handle(self, link: VehicleLink, msg) -> None:
        t, kind = link.t, msg.get_type()
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if kind == "HEARTBEAT":
            from pymavlink import mavutil

            if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_INVALID:  # a GCS or another companion
                return
            if t.sysid is None:
                t.sysid = src
            if link.spec.role == "follower":
                link.mav.srcSystem = t.sysid  # the companion shares its vehicle's system id
            if src != t.sysid:
                return
            if not link.asked_streams:  # its first HEARTBEAT, its system id known beforehand (--swarm) or not
                link.asked_streams = True
                link.request_streams(src, comp, self.cfg.stream_hz)
            t.compid = comp
            if msg.type != mavutil.mavlink.MAV_TYPE_FIXED_WING:
                raise ConfigError(
                    f"{link.name} ({link.spec.conn}): HEARTBEAT type {msg.type} is not MAV_TYPE_FIXED_WING "
                    f"({mavutil.mavlink.MAV_TYPE_FIXED_WING}); fwflock follow flies only fixed-wing vehicles"
                )
            t.fixed_wing = True
            if t.mode != msg.custom_mode and link.spec.role == "follower":
                in_guided = msg.custom_mode == GUIDED
                link.say_once("mode", f"mode {msg.custom_mode}: " + ("GUIDED, commanding" if in_guided else
                              "not GUIDED, not commanding"))  # fmt: skip
            t.mode = msg.custom_mode
            return
        if t.sysid is None or src != t.sysid:
            return
        if kind == "COMMAND_ACK":
            self._ack(link, msg)
            return
        if t.absorb(msg, self.cfg.aspd_error_scale):
            if kind == "GLOBAL_POSITION_INT" and link is self.leader and self.frame is None:
                self.frame = LocalFrame(t.lat, t.lon)  # the origin at the leader's first fix
            self._tick(link, msg)

    def _tick(self, link: VehicleLink, msg) -> None:
        """A valid state message: stamp it, and advance the leader clock."""
        boot_ms = getattr(msg, "time_boot_ms", None)  # VFR_HUD has none
        if link is self.leader:
            self.leader_read_at = getattr(msg, "read_at", self.leader_read_at)
            if boot_ms is not None:
                if self.clock_ms is not None and boot_ms < self.clock_ms - 5000:  # the leader rebooted
                    self.next_ms = None
                self.clock_ms = boot_ms if self.clock_ms is None else max(boot_ms, self.clock_ms)
                if self.next_ms is None or boot_ms < self.next_ms - 2 * self.sim.dt * 1000:
                    self.next_ms = boot_ms
        link.t.rx_wall, link.t.rx_clock = time.monotonic(), self.now()

    # --- commands --------------------------------------------------------------------------
    def _command(self, link: VehicleLink, command: int, params: list[float], tries: int = 0) -> None:
        t = link.t
        link.mav.command_long_send(t.sysid, t.compid, command, tries, *params)
        self.pending[(link.index, command)] = [params, time.monotonic(), tries + 1]
        self.commands[command] += 1

    def _ack(self, link: VehicleLink, msg) -> None:
        from pymavlink import mavutil

        entry = self.pending.pop((link.index, msg.command), None)
        if entry is None:
            return
        if msg.result == mavutil.mavlink.MAV_RESULT_ACCEPTED:
            self.acked[msg.command] += 1
            return
        name = mavutil.mavlink.enums["MAV_CMD"][msg.command].name
        link.say_once(f"ack {msg.command}", f"{name} refused (MAV_RESULT {msg.result})")
        if msg.command == mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.sent_speed.pop(link.index, None)  # try again at the next decision

    def _retry(self) -> None:
        from pymavlink import mavutil

        now = time.monotonic()
        for (index, command), (params, at, tries) in list(self.pending.items()):
            if now - at < self.cfg.ack_timeout:
                continue
            link = self.links[index]
            if tries >= self.cfg.ack_tries:
                del self.pending[(index, command)]
                name = mavutil.mavlink.enums["MAV_CMD"][command].name
                link.say_once(f"ack {command}", f"no COMMAND_ACK for {name} after {tries} tries")
                if command == mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED:
                    self.sent_speed.pop(index, None)
            elif link.t.mode == GUIDED or command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
                self._command(link, command, params, tries)
            else:
                del self.pending[(index, command)]  # it left GUIDED: the command no longer holds

    def _fly(self, link: VehicleLink, phi_d: float, v_d: float) -> None:
        """Send roll (SET_ATTITUDE_TARGET) and, when it changed, airspeed (MAV_CMD_DO_CHANGE_SPEED)."""
        from pymavlink import mavutil

        link.send_roll(phi_d, self.clock_ms or 0)
        self.commands["SET_ATTITUDE_TARGET"] += 1
        last = self.sent_speed.get(link.index)
        if last is None or abs(v_d - last) >= max(self.cfg.speed_step, 1e-9):
            self.sent_speed[link.index] = v_d
            self._command(link, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, [0.0, v_d, -1.0, 0.0, 0.0, 0.0, 0.0])

    def _heartbeats(self) -> None:
        from pymavlink import mavutil

        now = time.monotonic()
        if now - self.last_beat < 1.0:
            return
        self.last_beat = now
        m = mavutil.mavlink
        own = next((f.t.sysid for f in self.flown if f.t.sysid is not None), None)
        for link in self.links:
            if link.spec.role != "follower" and own is not None:
                link.mav.srcSystem = own  # to the leader and peers it speaks as (the first) own vehicle's companion
            link.heartbeat(m.MAV_TYPE_ONBOARD_CONTROLLER)
        if self.take_guided:
            for link in self.flown:
                t = link.t
                if link.index not in self.asked_guided and t.mode is not None:
                    self.asked_guided.add(link.index)
                    if t.mode != GUIDED:
                        link.say_once("take", "--take-guided: asking for GUIDED (MAV_CMD_DO_SET_MODE)")
                        flag = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                        self._command(link, m.MAV_CMD_DO_SET_MODE, [flag, GUIDED, 0, 0, 0, 0, 0])

    # --- deciding --------------------------------------------------------------------------
    def _age(self, link: VehicleLink) -> float:
        """Seconds since ``link``'s last valid state message: wall clock or leader clock, the larger."""
        t = link.t
        if t.rx_wall is None:
            return math.inf
        return max(time.monotonic() - t.rx_wall, self.now() - t.rx_clock)

    def _state(self, link: VehicleLink) -> torch.Tensor:
        """``[6]`` (x, y, psi, phi, v, 0) in fwflock's frame, as last received."""
        return local_state(self.frame, link.t)

    def _reckon(self, state: torch.Tensor, age: float) -> torch.Tensor:
        """``state`` carried forward ``round(age / dt)`` decision steps under eq. (1), roll and airspeed held."""
        steps = min(round(age / self.sim.dt), MAX_RECKONING)
        setpoint, eta = state[[3, 4]], torch.zeros(3)
        for _ in range(steps):  # a peer's few steps: as fwflock.safety.links carries a received state
            state = self.kinematics.step(state, setpoint, eta)
        return state

    def _decide(self) -> None:
        cfg, lead = self.cfg, self.leader
        if self._age(lead) > cfg.leader_timeout or not lead.t.ready() or self.frame is None:
            lead.say_once("stale", f"telemetry older than {cfg.leader_timeout:g} s: not commanding any follower")
            return
        lead.say_once("stale", "telemetry fresh")
        leader = self._state(lead)
        lt = lead.t
        nav = lt.nav_roll if lt.nav_roll is not None else lt.roll
        target = lt.airspeed + (lt.aspd_error if lt.aspd_error is not None else 0.0)
        setpoint = torch.tensor([nav, target])  # (phi_d^l, v_d^l) as flown now; see the module docstring
        self.leader_setpoint = (nav, target)
        ages = [self._age(link) for link in self.fleet]
        live = [link.t.ready() and a <= cfg.peer_timeout for link, a in zip(self.fleet, ages, strict=True)]
        rows = [self._state(link) if ok else torch.zeros(6) for link, ok in zip(self.fleet, live, strict=True)]
        for link, a, ok in zip(self.fleet, ages, live, strict=True):
            if link.t.rx_wall is None:
                continue
            if not ok:
                link.say_once("peer", f"telemetry older than {cfg.peer_timeout:g} s: dropped from the others' views")
            elif a > 1.5 * self.sim.dt:
                link.say_once("peer", "telemetry late: dead-reckoned in the others' views")
            elif "peer" in link.said:
                link.say_once("peer", "telemetry fresh again")
        states = torch.stack([leader, *rows])[:, :5].numpy()
        self.csv.write(csv_step(self.step, states, torch.tensor(live).numpy()))
        with torch.inference_mode():  # no autograd bookkeeping on the hot path
            decided = self._decide_flown(leader, setpoint, rows, ages, live)
        for slot, link, phi_d, v_d, over, latency in decided:
            ms = "" if latency is None else f"{latency * 1000:.3f}"
            self.decisions.write(
                f"{self.step},{self.clock_ms},{slot + 1},{link.t.sysid},{link.t.mode},{int(latency is not None)},"
                f"{phi_d:.6g},{v_d:.6g},{int(over)},{nav:.6g},{target:.6g},{ms}\r\n"
            )
        self.step += 1

    def _decide_flown(self, leader, setpoint, rows, ages, live) -> list:
        """Every flown follower's decision, each from its own view, in one batch (the policy row by row,
        the shield once): ``(slot, link, phi_d, v_d, shielded, latency [s] or None if not commanded)``."""
        cfg, views = self.cfg, []
        for slot, link in enumerate(self.fleet):
            if link.spec.role != "follower":
                continue
            if not (live[slot] and ages[slot] <= cfg.self_timeout):  # live: every view has the same others
                link.say_once("stale", f"own telemetry older than {cfg.self_timeout:g} s: not commanding it")
                continue
            link.say_once("stale", "own telemetry fresh")
            # its view: itself (as received) first, then every other live follower, dead-reckoned by its age
            others = [j for j in range(len(self.fleet)) if j != slot and live[j]]
            view = torch.stack([rows[slot]] + [self._reckon(rows[j], ages[j]) for j in others])
            age = [round(min(ages[j], MAX_RECKONING) / self.sim.dt) for j in others]
            wind = [drift(self.fleet[j].t) for j in (slot, *others)]  # for the shield's ground tracks
            views.append((slot, link, view, age, wind))
        if not views:
            return []
        followers = torch.stack([v for _, _, v, _, _ in views])  # [B, 1+J, 6]: the same J for every flown follower
        b, n = followers.shape[:2]
        active = torch.ones(b, n, dtype=torch.bool)
        obs = observe(leader[None].expand(b, 6), setpoint[None].expand(b, 2), followers, active)
        ego = torch.zeros_like(active)
        ego[:, 0] = True  # only slot 0 of each view decides; the others are what it sees
        obs = Observation(obs.s_e, obs.s_o, obs.s_o_mask, ego)
        acts = torch.cat([decide_each(self.actor, _row(obs, k), self.high) for k in range(b)])  # [B, 1+J, 2]
        over = torch.zeros(b, n, dtype=torch.bool)
        if self.guard is not None and n > 1:  # with no other follower in view there is nothing to keep apart
            age = torch.zeros(b, n, n - 1)
            age[:, 0] = torch.tensor([a for _, _, _, a, _ in views], dtype=age.dtype).reshape(b, n - 1)
            wind = torch.tensor([w for *_, w in views], dtype=followers.dtype)  # [B, 1+J, 2]
            acts, over = self.guard(obs, acts, age, relative_drift(wind, followers[..., PSI]))
        out = []
        for k, (slot, link, view, *_) in enumerate(views):
            phi_d, v_d = action_to_setpoint(view[0], acts[k, 0], self.sim).tolist()  # eqs. (4)-(5)
            latency = None
            if link.t.mode == GUIDED:
                self._fly(link, phi_d, v_d)
                latency = time.perf_counter() - self.leader_read_at
                self.latencies.append(latency)
            out.append((slot, link, phi_d, v_d, bool(over[k, 0]), latency))
        return out

    # --- the loop --------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool] | None = None) -> int:
        """Fly until every link is silent for ``end_timeout`` (or Ctrl-C, or ``stop()``); 0."""
        try:
            while stop is None or not stop():
                got = False
                for channel in self.channels:
                    for link, msg in channel.poll():
                        got = True
                        self._handle(link, msg)
                lead = self.leader
                if lead.t.rx_wall is not None and self._age(lead) > self.cfg.leader_timeout:
                    lead.say_once(
                        "stale", f"telemetry older than {self.cfg.leader_timeout:g} s: not commanding any follower"
                    )
                if self.next_ms is not None and self.clock_ms is not None and self.clock_ms >= self.next_ms:
                    self.next_ms += round(self.sim.dt * 1000)
                    self._decide()
                self._retry()
                self._heartbeats()
                last = max([link.t.rx_wall or 0.0 for link in self.links] + [self.started])
                if time.monotonic() - last > self.cfg.end_timeout:
                    print(f"follow: every link silent for {self.cfg.end_timeout:g} s: done", flush=True)
                    break
                if not got:
                    time.sleep(0.002)
        except KeyboardInterrupt:
            print("follow: interrupted: done", flush=True)
        finally:
            self.close()
        self.summary()
        return 0

    def summary(self) -> None:
        bad = sum((link.t.bad for link in self.links), Counter())
        rejected = sum(ch.rejected for ch in self.channels)
        print(
            f"follow: {self.step} decisions, {self.commands['SET_ATTITUDE_TARGET']} roll commands, "
            f"{sum(self.acked.values())} commands acknowledged; {sum(bad.values())} impossible values ignored"
            + (f" ({', '.join(f'{k} {v}' for k, v in sorted(bad.items()))})" if bad else "")
            + f"; {rejected} frames rejected (unsigned, badly signed or corrupt); files in {self.out}",
            flush=True,
        )
        if self.latencies:
            import numpy as np

            ms = 1000 * np.array(self.latencies)
            print(f"follow: latency from the leader's telemetry read to a roll command sent: median "
                  f"{np.median(ms):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms over {ms.size} commands",
                  flush=True)  # fmt: skip

    def close(self) -> None:
        for f in (getattr(self, "csv", None), getattr(self, "decisions", None), self.tlog):
            if f is not None and not f.closed:
                f.close()
        for channel in self.channels:
            channel.close()


def _spec(arg: str, role: str, name: str, flag: str) -> VehicleSpec:
    """``CONN`` or ``SYSID@CONN`` (a vehicle on a shared link, told apart by its system id)."""
    sysid, at, conn = arg.partition("@")
    if not at:
        return VehicleSpec(arg, role, name=name)
    if not (sysid.isdigit() and 1 <= int(sysid) <= 255 and conn):
        raise ConfigError(f"{flag} must be CONN or SYSID@CONN with SYSID in 1..255 (got {arg!r})")
    return VehicleSpec(conn, role, int(sysid), name=name)


def specs_from_args(self_conn: str, leader: str, peers: list[str]) -> list[VehicleSpec]:
    """The vehicles of ``--self``/``--leader``/``--peer``, each ``CONN`` or ``SYSID@CONN``."""
    return [
        _spec(leader, "leader", "leader", "--leader"),
        _spec(self_conn, "follower", "self", "--self"),
        *(_spec(p, "peer", f"peer {k + 1}", "--peer") for k, p in enumerate(peers)),
    ]


__all__ = [
    "Companion",
    "FollowConfig",
    "read_swarm",
    "specs_from_args",
]
