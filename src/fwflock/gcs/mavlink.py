"""The station on a MAVLink squad (``fwflock gcs --backend mavlink``): it shows the vehicles, flies the leader.

The vehicles are those of a ``vehicles.json`` (:mod:`fwflock.mavlink.sitl` writes one; any list of
ArduPlanes in that form will do). The station connects to each vehicle's ``gcs`` endpoint as a ground
station does (system id 255, component MAV_COMP_ID_MISSIONPLANNER, a HEARTBEAT every second), asks
for its state messages at :data:`STREAM_HZ`, and reads them as the companion does
(:meth:`fwflock.mavlink.link.Telemetry.absorb`: impossible values are dropped and counted). Once
per decision step it records every vehicle's latest state in the local frame of the vehicles' origin
and scores the step (eqs. 6-8), as the simulated backends do.

The operator's stick flies the leader through ArduPlane's GUIDED external control, as the companion
flies a follower: the roll with SET_ATTITUDE_TARGET (:data:`~fwflock.mavlink.link.ATTITUDE_MASK`)
when the command changes and once per decision step, well inside GUIDED_TIMEOUT; the airspeed with
MAV_CMD_DO_CHANGE_SPEED when it changes, resent each step until a COMMAND_ACK accepts it (at most
``SPEED_TRIES`` sends). The station commands the leader only while it reports GUIDED, and it never
sets a mode, arms or lands: the pilot puts the leader in GUIDED (``fwflock sitl --leader guided``
starts it there). If the station stops, or its link does, the leader's GUIDED_TIMEOUT makes it loiter.

The followers are flown by their companions (``fwflock follow``), so the page's join, leave, reset,
controller, pause and time-factor commands are refused with a line that says why; the station's clock
runs at the vehicles' ``speedup``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import torch

from fwflock.config import ConfigError, GcsConfig, RewardConfig, SimConfig
from fwflock.gcs.live import LiveFlight, _plain
from fwflock.gcs.record import Recorder
from fwflock.highfi.uav import LocalFrame
from fwflock.mavlink.link import GUIDED, VehicleLink, VehicleSpec, local_state, open_links
from fwflock.sim.kinematics import STATE_DIM

STREAM_HZ = 5.0
"""Rate [Hz] the station asks each vehicle for its state messages (MAV_CMD_SET_MESSAGE_INTERVAL)."""
STALE_S = 3.0
"""A follower whose last state is older than this [s, wall clock] is shown as gone."""
CONNECT_S = 10.0
"""Wall time [s] to wait for the leader's first state before giving up."""
SPEED_TRIES = 3
"""Sends of one airspeed command before giving up on its COMMAND_ACK."""
GCS_COMPONENT = 190
"""MAV_COMP_ID_MISSIONPLANNER: the component id ground stations use."""
MODE_NAMES = {0: "MANUAL", 5: "FBWA", 10: "AUTO", 11: "RTL", 12: "LOITER", 15: "GUIDED"}


def read_vehicles(path: str | Path) -> dict[str, Any]:
    """A ``vehicles.json`` (:mod:`fwflock.mavlink.sitl`), checked: one leader, followers, a ``gcs``
    endpoint for each; one-line ConfigErrors."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as e:
        raise ConfigError(f"--vehicles {path}: cannot read it ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"--vehicles {path}: not JSON ({e})") from None
    rows = doc.get("vehicles") if isinstance(doc, dict) else None
    if not isinstance(rows, list):
        raise ConfigError(f"--vehicles {path}: needs a 'vehicles' list (as fwflock sitl writes it)")
    for k, row in enumerate(rows):
        ok = isinstance(row, dict) and isinstance(row.get("sysid"), int) and 1 <= row["sysid"] <= 255
        ok = ok and row.get("role") in ("leader", "follower")
        ok = ok and isinstance(row.get("endpoints"), dict) and isinstance(row["endpoints"].get("gcs"), str)
        if not ok:
            raise ConfigError(
                f"--vehicles {path}: vehicle {k + 1} needs sysid (1..255), role (leader or follower) and "
                f"endpoints.gcs (a connection string); got {row}"
            )
    if sum(r["role"] == "leader" for r in rows) != 1:
        raise ConfigError(f"--vehicles {path}: needs exactly one leader")
    if len({r["sysid"] for r in rows}) != len(rows):
        raise ConfigError(f"--vehicles {path}: two vehicles share a system id")
    return doc


class MavlinkFlight(LiveFlight):
    """The squad of ``vehicles.json`` as a :class:`~fwflock.gcs.live.LiveFlight` for the station.

    Args:
        vehicles: the ``vehicles.json`` of the squad.
        cfg: the station's settings; ``backend`` is ``mavlink``, ``time_factor`` the vehicles' speedup.
        key: the MAVLink 2 signing key the vehicles use, or None.
        record: a folder to record the flight to, or None.
    """

    clock_fixed = "the vehicles keep their own clock: pause and time factor are not available with --backend mavlink"
    """Why the page's clock commands are refused (None on the simulated backends)."""

    def __init__(
        self, vehicles: str | Path, cfg: GcsConfig, key: bytes | None = None, record: str | Path | None = None
    ) -> None:
        doc = read_vehicles(vehicles)
        rows = sorted(doc["vehicles"], key=lambda r: (r["role"] != "leader", r["sysid"]))
        if len(rows) - 1 > cfg.max_followers:
            raise ConfigError(f"--vehicles {vehicles}: {len(rows) - 1} followers; the station shows at most "
                              f"{cfg.max_followers}")  # fmt: skip
        if doc.get("signing") and key is None:
            raise ConfigError(f"--vehicles {vehicles}: the vehicles sign their messages: give --signing-key FILE")
        self.source = str(vehicles)
        cfg = dataclasses.replace(cfg, followers=0, max_followers=max(1, len(rows) - 1))  # a slot per follower
        self.cfg, self.seed, self.highfi = cfg, 0, None
        self.world, self.policy_sim, self.reward_cfg = SimConfig(), SimConfig(), RewardConfig()
        self.controller, self.checkpoint = "flown by their companions", "mavlink"
        self.shield = self.shield_cfg = self.link_cfg = self.radio = None
        self.shielded: list[int] = []
        self.shield_steps = self.follower_steps = 0
        self.lock = threading.Lock()
        origin = doc.get("origin") or {}
        self.frame = LocalFrame(origin["lat"], origin["lon"]) if {"lat", "lon"} <= set(origin) else None
        specs = [
            VehicleSpec(r["endpoints"]["gcs"], "leader" if i == 0 else "peer", r["sysid"], f"{r['role']} {r['sysid']}")
            for i, r in enumerate(rows)
        ]
        self.channels, self.links = open_links(specs, key, None, GCS_COMPONENT)
        for link in self.links:
            link.who = "gcs"
        self.leader, self.fleet = self.links[0], self.links[1:]
        self.asked: set[int] = set()
        self.not_fixed_wing: set[int] = set()
        self.last_beat = -math.inf
        self.speed: list[Any] | None = None  # [airspeed, sends, acknowledged] of the last speed command
        self.sent: Counter[str] = Counter()
        self.recorder = Recorder(record) if record is not None else None
        self._connect()
        self._start()

    # --- the link ----------------------------------------------------------------------------
    def _heartbeat(self) -> None:
        from pymavlink import mavutil

        now = time.monotonic()
        if now - self.last_beat < 1.0:
            return
        self.last_beat = now
        for link in self.links:
            if not link.heartbeat(mavutil.mavlink.MAV_TYPE_GCS):
                link.say_once("link", "cannot send (is the vehicle's endpoint up?)")

    def poll(self) -> None:
        """Read every link: modes, states, acknowledgements; a HEARTBEAT to each every second."""
        from pymavlink import mavutil

        self._heartbeat()
        for channel in self.channels:
            for link, msg in channel.poll():
                t, kind, src = link.t, msg.get_type(), msg.get_srcSystem()
                if src != t.sysid:
                    continue
                if kind == "HEARTBEAT":
                    if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                        continue  # a companion or another station speaking as that vehicle
                    t.compid, t.mode = msg.get_srcComponent(), msg.custom_mode
                    t.fixed_wing = msg.type == mavutil.mavlink.MAV_TYPE_FIXED_WING
                    if not t.fixed_wing:
                        self.not_fixed_wing.add(link.index)
                    if link.index not in self.asked:
                        self.asked.add(link.index)
                        link.request_streams(src, t.compid, STREAM_HZ)
                elif kind == "COMMAND_ACK":
                    speed = msg.command == mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED
                    if link is self.leader and self.speed is not None and speed:
                        self.speed[2] = msg.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
                        if not self.speed[2]:
                            link.say_once("speed", f"airspeed {self.speed[0]:g} m/s refused (MAV_RESULT {msg.result})")
                elif t.absorb(msg, 0.01):
                    t.rx_wall = time.monotonic()
                    if link is self.leader and self.frame is None and t.lat is not None:
                        self.frame = LocalFrame(t.lat, t.lon)  # no origin given: the leader's first fix

    def _connect(self) -> None:
        """Wait for the leader's first HEARTBEAT (one line if it never comes). The command starts wings
        level at the leader's airspeed once known, else mid airspeed."""
        until = time.monotonic() + CONNECT_S
        while self.leader.t.mode is None:
            if time.monotonic() > until:
                self.close()
                raise ConfigError(
                    f"no HEARTBEAT from the leader at {self.leader.spec.conn} in {CONNECT_S:g} s: is the vehicle "
                    "(fwflock sitl) running, and is that its gcs endpoint?"
                )
            self.poll()
            time.sleep(0.02)
        v = self.leader.t.airspeed
        w = self.world
        self.command = torch.tensor([0.0, min(w.v_max, max(w.v_min, v)) if v else 0.5 * (w.v_min + w.v_max)])

    def _age(self, link: VehicleLink) -> float:
        return math.inf if link.t.rx_wall is None else time.monotonic() - link.t.rx_wall

    def _squad(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``[1 + max_followers, 6]`` every vehicle's latest state (followers in the slots of their order
        by system id) and ``[max_followers]`` which followers are live."""
        states = torch.zeros(1 + self.cfg.max_followers, STATE_DIM)
        live = torch.zeros(self.cfg.max_followers, dtype=torch.bool)
        if self.frame is None:  # no origin given and no fix yet
            return states, live
        if self.leader.t.ready():
            states[0] = local_state(self.frame, self.leader.t)
        for i, link in enumerate(self.fleet):
            if link.t.ready() and self._age(link) <= STALE_S:
                states[1 + i], live[i] = local_state(self.frame, link.t), True
        return states, live

    # --- the leader ---------------------------------------------------------------------------
    @property
    def leader_guided(self) -> bool:
        return self.leader.t.mode == GUIDED and self.leader.index not in self.not_fixed_wing

    def _fly_leader(self) -> None:
        """The operator's command to the leader, if it is in GUIDED (see the module docstring); a link
        that cannot send is said once, never raised (the engine flies on)."""
        try:
            self._command_leader()
        except OSError as e:
            self.leader.say_once("send", f"cannot send to the leader ({e.strerror or e})")

    def _command_leader(self) -> None:
        from pymavlink import mavutil

        t = self.leader.t
        if not self.leader_guided:
            return
        phi_d, v_d = (float(x) for x in self.command)
        self.leader.send_roll(phi_d, int(1000 * self.t * self.world.dt))
        self.sent["SET_ATTITUDE_TARGET"] += 1
        if self.speed is None or abs(self.speed[0] - v_d) > 1e-6:
            self.speed = [v_d, 0, False]
        if not self.speed[2] and self.speed[1] < SPEED_TRIES:
            self.speed[1] += 1
            m = mavutil.mavlink
            self.leader.mav.command_long_send(
                t.sysid, t.compid, m.MAV_CMD_DO_CHANGE_SPEED, self.speed[1] - 1, 0, v_d, -1, 0, 0, 0, 0
            )
            self.sent["MAV_CMD_DO_CHANGE_SPEED"] += 1

    def set_command(self, roll: float | None = None, airspeed: float | None = None) -> None:
        super().set_command(roll, airspeed)
        self.poll()
        self._fly_leader()  # at once, not at the next step

    # --- the station's flight ---------------------------------------------------------------
    def _start(self) -> None:
        """The record from the squad as it is now."""
        now, self.active = self._squad()
        self.joined_order = self.ids()
        self.flown = self.command.clone()
        self._begin_record(now)

    def step(self) -> None:
        """One decision step: read the links, fly the leader, record every vehicle's latest state."""
        t0 = time.perf_counter()
        self.poll()
        self._fly_leader()
        new, self.active = self._squad()
        self.joined_order = self.ids()
        self._end_step(new, t0)

    def _refuse(self, what: str) -> None:
        raise ConfigError(f"{what} is not available with --backend mavlink: the followers are flown by their "
                          "companions (fwflock follow)")  # fmt: skip

    def join(self) -> int:
        self._refuse("adding a follower")
        return -1

    def leave(self, slot: int | None = None) -> int:
        self._refuse("removing a follower")
        return -1

    def reset(self) -> None:
        self._refuse("reset")

    def set_controller(self, checkpoint: str) -> None:
        self._refuse("switching the followers' controller")

    def links_text(self) -> str:
        """The page's line on the MAVLink squad: the leader's mode, live followers, stale links."""
        t = self.leader.t
        mode = MODE_NAMES.get(t.mode, str(t.mode)) if t.mode is not None else "unknown"
        if self.leader.index in self.not_fixed_wing:
            lead = "leader is not fixed-wing (HEARTBEAT type): not commanded"
        elif t.mode == GUIDED:
            lead = "leader in GUIDED: the stick flies it"
        else:
            lead = f"leader in {mode}: not commanded (put it in GUIDED to fly it)"
        age = self._age(self.leader)
        stale = ", no state from the leader yet" if math.isinf(age) else ""
        stale = f", leader telemetry {age:.0f} s old" if STALE_S < age < math.inf else stale
        return f"MAVLink: {lead}{stale}; {int(self.active.sum())} of {len(self.fleet)} followers live"

    def summary(self) -> dict[str, Any]:
        doc = super().summary()
        doc.update(_plain({
            "vehicles": self.source,
            "modes": {str(link.t.sysid): MODE_NAMES.get(link.t.mode, link.t.mode) for link in self.links},
            "sent": dict(self.sent),
            "ignored": {str(link.t.sysid): dict(link.t.bad) for link in self.links if link.t.bad},
        }))  # fmt: skip
        return doc

    def finish(self) -> None:
        super().finish()
        self.close()

    def close(self) -> None:
        for channel in self.channels:
            channel.close()


__all__ = ["MavlinkFlight", "read_vehicles"]
