"""The MAVLink link layer that ``fwflock follow`` and ``fwflock gcs --backend mavlink`` share.

A :class:`VehicleSpec` names a vehicle to listen to; :func:`open_links` opens one :class:`Channel` per
distinct connection string and a :class:`VehicleLink` per vehicle on it. A channel carries one vehicle,
or several told apart by system id (a shared link: a telemetry mesh, or a router such as
mavlink-router, MAVProxy's ``--out`` or ``fwflock sitl --hub``). Each vehicle's :class:`Telemetry`
keeps the latest valid values it sent (:meth:`Telemetry.absorb` drops impossible ones and counts
them), and :func:`local_state` puts them in fwflock's local frame.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import time
from collections import Counter
from dataclasses import dataclass, field

import torch

from fwflock.config import ConfigError
from fwflock.highfi.uav import LocalFrame

GUIDED = 15
"""ArduPlane's GUIDED in HEARTBEAT.custom_mode."""
ATTITUDE_MASK = 0b01111110
"""SET_ATTITUDE_TARGET.type_mask for roll only. ArduPlane (``GCS_MAVLINK_Plane::handle_set_attitude_target``
in ``ArduPlane/GCS_Mavlink.cpp``) inverts the mask (``type_mask ^ 0xFF``), keeps ``& 0b10000111``
(attitude plus the three "rate" bits, which it reads as roll/pitch/yaw selectors) and forces the roll
when ``attitude_mask & 0b10000001``; pitch (bit 1) and yaw (bit 2) stay ignored, and throttle
(bit 6, ``type_mask & 0b01000000`` after inversion) too, so altitude and speed stay with TECS."""
COMPANION_COMPONENT = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER: the companion shares its vehicle's system id."""
INT32_MAX = 2**31 - 1


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle to listen to: its connection string, role and, if known, system id."""

    conn: str
    role: str  # "leader", "follower" (flown here) or "peer" (a follower flown by another process)
    sysid: int | None = None
    name: str = ""


@dataclass
class Telemetry:
    """The latest valid values a vehicle sent (SI units, radians); None until received."""

    sysid: int | None = None
    compid: int = 1
    fixed_wing: bool | None = None
    mode: int | None = None
    lat: float | None = None  # deg
    lon: float | None = None
    vn: float = 0.0  # ground velocity north, east [m/s]
    ve: float = 0.0
    roll: float | None = None
    yaw: float | None = None
    airspeed: float | None = None
    nav_roll: float | None = None
    aspd_error: float | None = None  # [m/s]
    rx_wall: float | None = None  # wall time of the last valid state message
    rx_clock: float | None = None  # leader clock [s] at that message
    bad: Counter = field(default_factory=Counter)

    def ready(self) -> bool:
        return None not in (self.lat, self.roll, self.yaw, self.airspeed)

    def absorb(self, msg, aspd_error_scale: float) -> bool:
        """Keep the values of a state message (GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD or
        NAV_CONTROLLER_OUTPUT) when they are possible; an impossible one (NaN, INT32_MAX latitude, out
        of range) is dropped and counted in :attr:`bad`. True for a valid GLOBAL_POSITION_INT,
        ATTITUDE or VFR_HUD: a fresh state."""
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            ok = msg.lat != INT32_MAX and abs(msg.lat) <= 900_000_000 and abs(msg.lon) <= 1_800_000_000
            if ok and not (msg.lat == 0 and msg.lon == 0):  # 0, 0: no fix
                self.lat, self.lon, self.vn, self.ve = msg.lat * 1e-7, msg.lon * 1e-7, msg.vx / 100.0, msg.vy / 100.0
                return True
        elif kind == "ATTITUDE":
            if _finite(msg.roll, msg.yaw) and abs(msg.roll) <= math.pi and abs(msg.yaw) <= 2 * math.pi:
                self.roll, self.yaw = float(msg.roll), float(msg.yaw)
                return True
        elif kind == "VFR_HUD":
            if _finite(msg.airspeed) and 0 <= msg.airspeed < 100:
                self.airspeed = float(msg.airspeed)
                return True
        elif kind == "NAV_CONTROLLER_OUTPUT":
            ok = _finite(msg.nav_roll, msg.aspd_error) and abs(msg.nav_roll) <= 90
            if ok and abs(msg.aspd_error * aspd_error_scale) < 100:  # [m/s]
                self.nav_roll, self.aspd_error = math.radians(msg.nav_roll), float(msg.aspd_error) * aspd_error_scale
                return False
        else:
            return False
        self.bad[kind] += 1
        return False


def local_state(frame: LocalFrame, t: Telemetry) -> torch.Tensor:
    """``[6]`` (x, y, psi, phi, v, 0) in fwflock's frame from what ``t`` last received (``t.ready()``)."""
    x, y = frame.to_xy(math.radians(t.lat), math.radians(t.lon))
    psi = (-t.yaw + math.pi) % (2 * math.pi) - math.pi  # ArduPilot's yaw is clockwise from north
    return torch.tensor([x, y, psi, t.roll, t.airspeed, 0.0])


def drift(t: Telemetry) -> tuple[float, float]:
    """(x, y) [m/s] in fwflock's frame: the ground velocity ``t`` reports (GLOBAL_POSITION_INT) less
    its airspeed along its heading, the wind the vehicle flies in (``t.ready()``)."""
    psi = -t.yaw
    return t.vn - t.airspeed * math.cos(psi), -t.ve - t.airspeed * math.sin(psi)


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


class Channel:
    """One MAVLink connection and the vehicles it carries: one, or several told apart by system id (a
    shared link: a telemetry mesh, or a router such as mavlink-router or MAVProxy that merges them)."""

    def __init__(self, conn: str, name: str, key: bytes | None, component: int) -> None:
        os.environ.setdefault("MAVLINK20", "1")  # before pymavlink's first import: MAVLink 2 framing
        from pymavlink import mavutil

        self.url = conn
        try:
            self.conn = mavutil.mavlink_connection(
                conn, source_system=255, source_component=component, dialect="ardupilotmega", autoreconnect=False
            )  # each vehicle on it sends with its own encoder (VehicleLink.mav)
        except Exception as e:  # pymavlink raises what its transports raise
            raise ConfigError(f"{name}: cannot open {conn!r} ({type(e).__name__}: {e})") from None
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None)
        self.links: list[VehicleLink] = []
        self.rejected = 0  # frames dropped: unsigned, wrongly signed or corrupt

    def poll(self) -> list[tuple[VehicleLink, object]]:
        """The messages waiting, each with the vehicle it is for (on a shared link: by its source system
        id; others are dropped), bad frames counted and dropped."""
        out = []
        by_sysid = {link.spec.sysid: link for link in self.links}
        for _ in range(1000):  # a bounded drain per loop: one flooding link cannot starve the others
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError) as e:
                self.links[0].say_once("link", f"receive error ({type(e).__name__}: {e})")
                break
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self.rejected += 1
                continue
            link = self.links[0] if len(self.links) == 1 else by_sysid.get(msg.get_srcSystem())
            if link is None:
                continue
            msg.read_at = time.perf_counter()  # the start of a decision's latency
            link.log(msg)
            out.append((link, msg))
        return out

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


def open_links(
    specs: list[VehicleSpec], key: bytes | None, tlog, component: int = COMPANION_COMPONENT
) -> tuple[list[Channel], list[VehicleLink]]:
    """A :class:`VehicleLink` per vehicle of ``specs``, on one :class:`Channel` per distinct connection
    string; vehicles that share one must each have their system id."""
    channels: dict[str, Channel] = {}
    links: list[VehicleLink] = []
    try:
        for i, spec in enumerate(specs):
            name = spec.name or f"{spec.role} {i}"
            shared = [s for s in specs if s.conn == spec.conn]
            if len(shared) > 1 and any(s.sysid is None for s in shared):
                raise ConfigError(
                    f"{spec.conn} carries {len(shared)} vehicles: give each its system id (SYSID@CONN, or sysid in "
                    "the swarm file)"
                )
            if spec.conn not in channels:
                channels[spec.conn] = Channel(spec.conn, name, key, component)
            links.append(VehicleLink(spec, i, channels[spec.conn], tlog, component))
    except ConfigError:
        for ch in channels.values():
            ch.close()
        raise
    return list(channels.values()), links


class VehicleLink:
    """One vehicle on a :class:`Channel`: what it has sent, and a MAVLink encoder of its own on the
    channel's connection (its own source ids and sequence, the channel's signing)."""

    def __init__(self, spec: VehicleSpec, index: int, channel: Channel, tlog, component: int) -> None:
        self.spec, self.index, self.name = spec, index, spec.name or f"{spec.role} {index}"
        self.channel = channel
        channel.links.append(self)
        conn = channel.conn
        own = spec.sysid if spec.role == "follower" else None
        self.mav = type(conn.mav)(conn, srcSystem=own or 255, srcComponent=component)
        self.mav.signing = conn.mav.signing  # one signing state (key, timestamp) per connection
        self.tlog = tlog
        self.mav.set_send_callback(self.log)
        self.t = Telemetry(sysid=spec.sysid)
        self.asked_streams = False  # SET_MESSAGE_INTERVAL sent
        self.said: dict[str, str] = {}
        self.who = "follow"  # the command that speaks in :meth:`say_once`

    def log(self, msg) -> None:
        """Append ``msg`` (received or sent) to the ``.tlog``, if any."""
        if self.tlog is not None:
            usec = int(time.time() * 1e6) & ~3
            self.tlog.write(struct.pack(">Q", usec) + bytes(msg.get_msgbuf()))

    def say_once(self, topic: str, line: str) -> None:
        """Print ``line`` when it differs from the last one said on ``topic``."""
        if self.said.get(topic) != line:
            self.said[topic] = line
            print(f"{self.who}: {self.name}: {line}", flush=True)

    def heartbeat(self, mav_type: int) -> bool:
        """Send a HEARTBEAT as a ``mav_type`` node that is no autopilot; False if it could not leave (a
        ``udpin:`` link before the vehicle spoke has nowhere to send yet)."""
        from pymavlink import mavutil

        m = mavutil.mavlink
        try:
            self.mav.heartbeat_send(mav_type, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        except OSError:
            return False
        return True

    def send_roll(self, phi_d: float, boot_ms: int) -> None:
        """Command the roll ``phi_d`` [rad] in GUIDED: SET_ATTITUDE_TARGET with q = (roll phi_d, pitch 0,
        yaw 0) and :data:`ATTITUDE_MASK` (roll only)."""
        t = self.t
        c, s = math.cos(phi_d / 2), math.sin(phi_d / 2)
        self.mav.set_attitude_target_send(
            boot_ms & 0xFFFFFFFF, t.sysid, t.compid, ATTITUDE_MASK, [c, s, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0
        )

    def request_streams(self, sysid: int, compid: int, hz: float) -> None:
        """Ask the vehicle for its state messages at ``hz`` (MAV_CMD_SET_MESSAGE_INTERVAL, interval in
        microseconds; its COMMAND_ACK is not awaited: at worst the rates stay the vehicle's; 0: ask nothing)."""
        from pymavlink import mavutil

        if hz <= 0:
            return
        m = mavutil.mavlink
        for msg_id in (m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, m.MAVLINK_MSG_ID_ATTITUDE, m.MAVLINK_MSG_ID_VFR_HUD,
                       m.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT):  # fmt: skip
            self.mav.command_long_send(
                sysid, compid, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0
            )


__all__ = [
    "ATTITUDE_MASK",
    "COMPANION_COMPONENT",
    "GUIDED",
    "Channel",
    "Telemetry",
    "VehicleLink",
    "VehicleSpec",
    "local_state",
    "open_links",
]
