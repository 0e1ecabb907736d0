"""A JSBSim X8 that speaks MAVLink 2 as ArduPlane does: :class:`SimVehicle`.

Each vehicle wraps one :class:`fwflock.highfi.uav.X8` (JSBSim with its roll, airspeed and altitude
hold) and offers it on one or more UDP endpoints through pymavlink (the ``ardupilotmega``
dialect, MAVLink 2). An endpoint is ``udpin:HOST:PORT`` on the vehicle's side: the vehicle binds the
port and answers every address that has sent it a datagram, so a companion or a ground station
connects with ``udpout:HOST:PORT`` and must send first (a HEARTBEAT, as MAVProxy and every
companion do). Time is simulated: ``time_boot_ms`` is JSBSim's clock.

What it sends, per endpoint, at ArduPlane's default stream rates (``STREAM_RATES``):

=====================  =====  ==========================================================
message                [Hz]   ArduPlane stream (``MAVn_*`` / ``SRn_*`` parameter)
=====================  =====  ==========================================================
HEARTBEAT              1      always
SYS_STATUS             1      EXT_STAT
NAV_CONTROLLER_OUTPUT  1      EXT_STAT
GLOBAL_POSITION_INT    1      POSITION
ATTITUDE               1      EXTRA1
VFR_HUD                1      EXTRA2
WIND                   1      EXTRA3
=====================  =====  ==========================================================

ArduPlane's defaults are 1 Hz for every one of these streams
(``libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp``, ``APM_BUILD_ArduPlane``: RAW_SENS, EXT_STAT,
RC_CHAN, RAW_CTRL, POSITION, EXTRA1, EXTRA2, EXTRA3 all 1, PARAMS 10, ADSB 5). A client raises
them as it would on ArduPlane: ``MAV_CMD_SET_MESSAGE_INTERVAL`` (answered with COMMAND_ACK) or
``REQUEST_DATA_STREAM`` (no answer), per endpoint.

What it accepts (each COMMAND_LONG answered with COMMAND_ACK):

- ``SET_MODE`` and ``MAV_CMD_DO_SET_MODE`` with ArduPlane's custom modes (``MODES``); SET_MODE is
  acknowledged with ``command = 11`` (the SET_MODE message id), as ArduPilot's GCS_Common does.
- ``SET_ATTITUDE_TARGET``, in GUIDED only (``ArduPlane/GCS_Mavlink.cpp``, handle of
  MAVLINK_MSG_ID_SET_ATTITUDE_TARGET): the type_mask is inverted (``^ 0xFF``), ``attitude_mask =
  inverted & 0b10000111``, and the roll is forced when ``attitude_mask & 0b10000001`` or
  ``attitude_mask == 0b10000000``: the quaternion's Euler roll becomes the forced roll and its time
  is stamped. ``ArduPlane/mode_guided.cpp`` ``ModeGuided::update()``: while that roll is younger than
  ``GUIDED_TIMEOUT`` it is ``nav_roll_cd``, clamped to the roll limit; after that GUIDED flies its
  waypoint again, a loiter around where it was entered, which this model flies as a constant-bank
  circle of ``WP_LOITER_RAD`` at the target airspeed. Pitch and throttle stay with the autopilot
  (altitude and airspeed hold).
- ``MAV_CMD_DO_CHANGE_SPEED`` (``Plane::do_change_speed``): speed type 0 (airspeed) within
  [AIRSPEED_MIN, AIRSPEED_MAX] sets the target airspeed, -2 restores the cruise airspeed; anything
  else is refused with MAV_RESULT_FAILED, as ArduPlane does (type 1, ground speed, is not modelled:
  UNSUPPORTED).
- ``MAV_CMD_GUIDED_CHANGE_SPEED`` (``handle_command_int_guided_slew_commands``; COMMAND_LONG or
  COMMAND_INT): FAILED outside GUIDED, DENIED for a speed type other than airspeed or a speed
  outside [AIRSPEED_MIN, AIRSPEED_MAX], else ACCEPTED (the change is immediate; the slew rate,
  param3, is ignored).
- ``PARAM_REQUEST_LIST`` / ``PARAM_REQUEST_READ`` for the few parameters of :class:`VehicleParams`.

Modes: GUIDED as above (a vehicle that starts in GUIDED flies straight and level for its first
GUIDED_TIMEOUT, as if told so at boot); AUTO flies ``SimVehicle.program`` when one is set (the
leader's schedule in ``fwflock sitl``); LOITER, RTL and AUTO without a program loiter; FBWA and MANUAL with centred
sticks fly wings level. Every vehicle starts armed and flying. Invalid values (a NaN quaternion, a
NaN or out-of-range speed, an unknown mode) are ignored and counted in ``SimVehicle.counts`` and
SYS_STATUS ``errors_count1``; SET_ATTITUDE_TARGET outside GUIDED in ``errors_count2``.

Signing (MAVLink 2): with a 32-byte key the vehicle signs everything it sends and refuses every
unsigned or wrongly signed message (``allow_unsigned_callback`` returns False); those arrive as
pymavlink's BAD_DATA and are counted (``counts["refused"]``, SYS_STATUS ``errors_count3``).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from fwflock.config import ConfigError, SimConfig
from fwflock.highfi.uav import FT, X8

MODES = {"MANUAL": 0, "FBWA": 5, "AUTO": 10, "RTL": 11, "LOITER": 12, "GUIDED": 15}
"""ArduPlane's ``custom_mode`` numbers (``ArduPlane/mode.h``, ``Mode::Number``)."""
MODE_NAMES = {v: k for k, v in MODES.items()}
LOITERING = (MODES["AUTO"], MODES["RTL"], MODES["LOITER"])
STREAM_RATES = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "NAV_CONTROLLER_OUTPUT": 1.0,
    "GLOBAL_POSITION_INT": 1.0,
    "ATTITUDE": 1.0,
    "VFR_HUD": 1.0,
    "WIND": 1.0,
}
"""Default rate [Hz] of each message sent, ArduPlane's (see the module docstring)."""
DATA_STREAMS = {
    2: ("SYS_STATUS", "NAV_CONTROLLER_OUTPUT"),  # MAV_DATA_STREAM_EXTENDED_STATUS
    6: ("GLOBAL_POSITION_INT",),  # MAV_DATA_STREAM_POSITION
    10: ("ATTITUDE",),  # MAV_DATA_STREAM_EXTRA1
    11: ("VFR_HUD",),  # MAV_DATA_STREAM_EXTRA2
    12: ("WIND",),  # MAV_DATA_STREAM_EXTRA3
}
"""REQUEST_DATA_STREAM's stream ids -> the messages of that stream (MAV_DATA_STREAM_ALL = 0: all)."""
COMPONENT = 1  # MAV_COMP_ID_AUTOPILOT1
SET_MODE_ID = 11  # the SET_MODE message id, ArduPilot's COMMAND_ACK.command for it


def require_pymavlink():
    """pymavlink's ``mavutil`` with MAVLink 2 and the ardupilotmega dialect, or a one-line ConfigError."""
    os.environ["MAVLINK20"] = "1"  # before the dialect is chosen: MAVLink 1 cannot sign
    try:
        from pymavlink import mavutil
    except ImportError as e:
        raise ConfigError("MAVLink needs pymavlink: pip install 'fwflock[mavlink]'") from e
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        mavutil.set_dialect("ardupilotmega")
    return mavutil


@dataclass
class VehicleParams:
    """The ArduPlane parameters this model honours (same names; all in SI units)."""

    guided_timeout: float = 3.0
    """GUIDED_TIMEOUT [s]: how long a forced roll holds. ArduPlane's default."""
    roll_limit_deg: float = math.degrees(SimConfig().roll_bound)
    """ROLL_LIMIT_DEG [deg]: the clamp of every roll setpoint (ArduPlane's default is 45; ours is r_bd)."""
    airspeed_min: float = SimConfig().v_min
    """AIRSPEED_MIN [m/s] (SimConfig.v_min)."""
    airspeed_max: float = SimConfig().v_max
    """AIRSPEED_MAX [m/s] (SimConfig.v_max)."""
    airspeed_cruise: float = 15.0
    """AIRSPEED_CRUISE [m/s]: the target airspeed until a speed command."""
    loiter_radius: float = 60.0
    """WP_LOITER_RAD [m]: loiter circle radius, > 0 clockwise. ArduPlane's default."""
    gravity: float = field(default=9.80665)
    """[m/s^2], for the loiter bank."""

    def as_mavlink(self) -> dict[str, float]:
        return {
            "GUIDED_TIMEOUT": self.guided_timeout,
            "ROLL_LIMIT_DEG": self.roll_limit_deg,
            "AIRSPEED_MIN": self.airspeed_min,
            "AIRSPEED_MAX": self.airspeed_max,
            "AIRSPEED_CRUISE": self.airspeed_cruise,
            "WP_LOITER_RAD": self.loiter_radius,
        }


class _Endpoint:
    """One pymavlink connection and its own stream intervals (ArduPilot keeps rates per channel)."""

    def __init__(self, conn, rates: dict[str, float]) -> None:
        self.conn = conn
        self.period = {name: 1.0 / hz for name, hz in rates.items()}  # [s]; absent: not sent
        self.due: dict[str, float] = dict.fromkeys(self.period, 0.0)
        self.heard = False  # a valid message arrived (a client is connected)

    def set_period(self, name: str, period: float | None, now: float) -> None:
        if period is None:
            self.period.pop(name, None)
        else:
            self.period[name] = period
            self.due[name] = now


def euler_roll(q: Sequence[float]) -> float:
    """Euler roll [rad] of a (w, x, y, z) quaternion (ZYX order, as ArduPilot's get_euler_roll)."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


class SimVehicle:
    """One X8 offered as an ArduPlane on MAVLink endpoints.

    Args:
        x8: the simulated aircraft (its altitude at creation is held).
        sysid: MAVLink system id (1..255).
        endpoints: vehicle-side connection strings, e.g. ``["udpin:127.0.0.1:14560"]``, or ports of a
            :class:`~fwflock.mavlink.hub.Hub` (opened and signed by the hub).
        mode: the starting mode (a name of ``MODES``).
        params: the ArduPlane parameters honoured.
        signing_key: 32 bytes: sign what is sent, refuse what is not signed with it.
    """

    def __init__(
        self,
        x8: X8,
        sysid: int,
        endpoints: Sequence,
        mode: str = "GUIDED",
        params: VehicleParams | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        mavutil = require_pymavlink()
        self.mavlink = mavutil.mavlink
        self.x8, self.sysid, self.params = x8, sysid, params or VehicleParams()
        self.mode = MODES[mode]
        self.counts: Counter[str] = Counter()
        self.target_airspeed = self.params.airspeed_cruise
        self.altitude_setpoint = x8.altitude
        self.forced_roll: float | None = None  # [rad], from SET_ATTITUDE_TARGET
        self.forced_at = -math.inf  # sim time [s] of the last forced roll
        self.nav_roll = 0.0  # [rad], the roll the autopilot flies to
        # AUTO's mission: sim time [s] -> (phi_d [rad], v_d [m/s]) (the leader's); None: AUTO loiters
        self.program: Callable[[float], tuple[float, float]] | None = None
        if self.mode == MODES["GUIDED"]:  # straight and level until commanded, then GUIDED_TIMEOUT applies
            self.forced_roll, self.forced_at = 0.0, x8.time
        self.endpoints: list[_Endpoint] = []
        try:
            for url in endpoints:
                if not isinstance(url, str):  # a hub's port
                    self.endpoints.append(_Endpoint(url, STREAM_RATES))
                    continue
                conn = mavutil.mavlink_connection(
                    url, source_system=sysid, source_component=COMPONENT, dialect="ardupilotmega"
                )
                if signing_key is not None:
                    conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=_refuse_unsigned)
                self.endpoints.append(_Endpoint(conn, STREAM_RATES))
        except OSError as e:
            self.close()
            raise ConfigError(f"vehicle {sysid}: cannot open {url}: {e.strerror or e}") from None

    def close(self) -> None:
        for ep in self.endpoints:
            ep.conn.close()

    @property
    def time(self) -> float:
        return self.x8.time

    @property
    def mode_name(self) -> str:
        return MODE_NAMES[self.mode]

    # -- flying ------------------------------------------------------------------------------

    def loiter_roll(self) -> float:
        """The bank [rad] of a circle of WP_LOITER_RAD at the current airspeed (clockwise: right)."""
        p = self.params
        v = self.x8.state()[4]
        phi = math.atan(v * v / (p.gravity * abs(p.loiter_radius)))
        return math.copysign(phi, p.loiter_radius)

    def guided_roll_active(self) -> bool:
        return self.forced_roll is not None and self.time - self.forced_at < self.params.guided_timeout

    def setpoints(self) -> tuple[float, float]:
        """(phi_d [rad], v_d [m/s]) the autopilot flies now, by mode (see the module docstring)."""
        if self.mode == MODES["AUTO"] and self.program is not None:
            return self.program(self.time)
        limit = math.radians(self.params.roll_limit_deg)
        if self.mode == MODES["GUIDED"]:
            roll = self.forced_roll if self.guided_roll_active() else self.loiter_roll()
        elif self.mode in LOITERING:
            roll = self.loiter_roll()
        else:  # FBWA or MANUAL, sticks centred
            roll = 0.0
        return max(-limit, min(limit, roll)), self.target_airspeed

    def step(self) -> None:
        """Read what arrived, fly one JSBSim step, then send what is due."""
        self.receive()
        self.nav_roll, v_d = self.setpoints()
        self.x8.set_setpoints(self.nav_roll, v_d)
        self.x8.run(self.x8.fdm.get_delta_t())
        self.send_due()

    # -- receiving ---------------------------------------------------------------------------

    def receive(self) -> None:
        for ep in self.endpoints:
            while (msg := ep.conn.recv_msg()) is not None:
                self._handle(ep, msg)

    def _handle(self, ep: _Endpoint, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")):
                self.counts["refused"] += 1
            return
        ep.heard = True
        if getattr(msg, "target_system", self.sysid) not in (self.sysid, 0):
            return  # addressed to another vehicle
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(ep, msg)

    def _ack(self, ep: _Endpoint, msg, command: int, result: int) -> None:
        ep.conn.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _set_mode(self, custom_mode: float) -> int:
        mav = self.mavlink
        if not math.isfinite(custom_mode) or int(custom_mode) not in MODE_NAMES:
            self.counts["invalid"] += 1
            return mav.MAV_RESULT_FAILED
        new = int(custom_mode)
        if new == MODES["GUIDED"] and self.mode != new:
            self.forced_roll = None  # entering GUIDED starts from its loiter, as ModeGuided::_enter
        self.mode = new
        return mav.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, ep: _Endpoint, msg) -> None:
        mav = self.mavlink
        if not msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.counts["invalid"] += 1
            self._ack(ep, msg, SET_MODE_ID, mav.MAV_RESULT_UNSUPPORTED)
            return
        self._ack(ep, msg, SET_MODE_ID, self._set_mode(msg.custom_mode))

    def _on_set_attitude_target(self, ep: _Endpoint, msg) -> None:
        if self.mode != MODES["GUIDED"]:
            self.counts["not_guided"] += 1
            return
        attitude_mask = (msg.type_mask ^ 0xFF) & 0b10000111  # ArduPlane/GCS_Mavlink.cpp: q plus rpy
        if not (attitude_mask & 0b10000001 or attitude_mask == 0b10000000):
            return  # roll not part of it
        if not all(math.isfinite(c) for c in msg.q) or abs(math.fsum(c * c for c in msg.q) - 1.0) > 0.1:
            self.counts["invalid"] += 1
            return
        self.forced_roll = euler_roll(msg.q)
        self.forced_at = self.time

    def _on_command_long(self, ep: _Endpoint, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._ack(ep, msg, msg.command, self._command(ep, msg.command, p))

    def _on_command_int(self, ep: _Endpoint, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        self._ack(ep, msg, msg.command, self._command(ep, msg.command, p))

    def _command(self, ep: _Endpoint, command: int, p: tuple[float, ...]) -> int:
        mav = self.mavlink
        if command == mav.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[0]) or not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self.counts["invalid"] += 1
                return mav.MAV_RESULT_UNSUPPORTED
            return self._set_mode(p[1])
        if command == mav.MAV_CMD_DO_CHANGE_SPEED:  # Plane::do_change_speed
            if p[0] == mav.SPEED_TYPE_GROUNDSPEED:
                return mav.MAV_RESULT_UNSUPPORTED
            if p[0] == mav.SPEED_TYPE_AIRSPEED and p[1] == -2.0:
                self.target_airspeed = self.params.airspeed_cruise
                return mav.MAV_RESULT_ACCEPTED
            if p[0] == mav.SPEED_TYPE_AIRSPEED and self._in_envelope(p[1]):
                self.target_airspeed = float(p[1])
                return mav.MAV_RESULT_ACCEPTED
            self.counts["invalid"] += 1
            return mav.MAV_RESULT_FAILED
        if command == mav.MAV_CMD_GUIDED_CHANGE_SPEED:  # handle_command_int_guided_slew_commands
            if self.mode != MODES["GUIDED"]:
                self.counts["not_guided"] += 1
                return mav.MAV_RESULT_FAILED
            if not math.isfinite(p[0]) or int(p[0]) != mav.SPEED_TYPE_AIRSPEED or not self._in_envelope(p[1]):
                self.counts["invalid"] += 1
                return mav.MAV_RESULT_DENIED
            self.target_airspeed = float(p[1])
            return mav.MAV_RESULT_ACCEPTED
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(ep, p[0], p[1])
        if command == mav.MAV_CMD_REQUEST_MESSAGE:
            name = self._message_name(p[0])
            if name is None:
                return mav.MAV_RESULT_DENIED
            self.send(ep.conn, name)
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _in_envelope(self, speed: float) -> bool:
        return math.isfinite(speed) and self.params.airspeed_min <= speed <= self.params.airspeed_max

    def _message_name(self, msg_id: float) -> str | None:
        if not math.isfinite(msg_id):
            return None
        cls = self.mavlink.mavlink_map.get(int(msg_id))
        name = cls.msgname if cls is not None else None
        return name if name in STREAM_RATES else None

    def _set_interval(self, ep: _Endpoint, msg_id: float, interval_us: float) -> int:
        mav = self.mavlink
        name = self._message_name(msg_id)
        if name is None or not math.isfinite(interval_us):
            self.counts["invalid"] += 1
            return mav.MAV_RESULT_DENIED
        if interval_us == -1:
            ep.set_period(name, None, self.time)
        elif interval_us == 0:
            ep.set_period(name, 1.0 / STREAM_RATES[name], self.time)
        elif interval_us > 0:
            ep.set_period(name, max(interval_us * 1e-6, 0.01), self.time)
        else:
            self.counts["invalid"] += 1
            return mav.MAV_RESULT_DENIED
        return mav.MAV_RESULT_ACCEPTED

    def _on_request_data_stream(self, ep: _Endpoint, msg) -> None:
        streams = DATA_STREAMS.values() if msg.req_stream_id == 0 else [DATA_STREAMS.get(msg.req_stream_id, ())]
        for names in streams:
            for name in names:
                ok = msg.start_stop and msg.req_message_rate > 0
                ep.set_period(name, 1.0 / msg.req_message_rate if ok else None, self.time)

    def _on_param_request_list(self, ep: _Endpoint, msg) -> None:
        values = self.params.as_mavlink()
        for i, (name, value) in enumerate(values.items()):
            self._param_value(ep, name, value, i, len(values))

    def _on_param_request_read(self, ep: _Endpoint, msg) -> None:
        values = self.params.as_mavlink()
        names = list(values)
        name = msg.param_id if msg.param_index < 0 else names[msg.param_index] if msg.param_index < len(names) else ""
        if name in values:
            self._param_value(ep, name, values[name], names.index(name), len(names))

    def _param_value(self, ep: _Endpoint, name: str, value: float, index: int, count: int) -> None:
        ep.conn.mav.param_value_send(name.encode(), value, self.mavlink.MAV_PARAM_TYPE_REAL32, count, index)

    # -- sending -----------------------------------------------------------------------------

    def send_due(self) -> None:
        now = self.time
        for ep in self.endpoints:
            for name, period in ep.period.items():
                if now >= ep.due.get(name, 0.0) - 1e-9:
                    self.send(ep.conn, name)
                    ep.due[name] = now + period

    def send(self, conn, name: str) -> None:
        """Send one message ``name`` of :data:`STREAM_RATES` on ``conn`` now."""
        mav, f = self.mavlink, self.x8.fdm
        boot_ms = int(self.time * 1000) & 0xFFFFFFFF
        psi_deg = f["attitude/psi-deg"] % 360.0
        airspeed = f["velocities/vt-fps"] * FT
        if name == "HEARTBEAT":
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
            if self.mode == MODES["MANUAL"]:
                base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            elif self.mode == MODES["FBWA"]:
                base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            else:  # GCS_MAVLINK_Plane::base_mode: AUTO, RTL, LOITER, GUIDED
                base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            conn.mav.heartbeat_send(
                mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, mav.MAV_STATE_ACTIVE
            )
        elif name == "SYS_STATUS":
            sensors = (
                mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
                | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
                | mav.MAV_SYS_STATUS_SENSOR_GPS
            )
            c = self.counts
            # ArduPilot sets a health bit for what has not failed, present or not: a geofence that is not
            # there has not breached (ground stations read a missing GEOFENCE health bit as a breach)
            health = sensors | mav.MAV_SYS_STATUS_GEOFENCE
            conn.mav.sys_status_send(
                sensors, sensors, health, 0, 12600, -1, -1, 0, 0,
                min(c["invalid"], 65535), min(c["not_guided"], 65535), min(c["refused"], 65535), 0,
            )  # fmt: skip
        elif name == "GLOBAL_POSITION_INT":
            alt = self.x8.altitude
            conn.mav.global_position_int_send(
                boot_ms,
                round(f["position/lat-geod-deg"] * 1e7),
                round(f["position/long-gc-deg"] * 1e7),
                round(alt * 1000),
                round(alt * 1000),  # home is at sea level
                round(f["velocities/v-north-fps"] * FT * 100),
                round(f["velocities/v-east-fps"] * FT * 100),
                round(f["velocities/v-down-fps"] * FT * 100),
                round(psi_deg * 100) % 36000,
            )
        elif name == "ATTITUDE":
            yaw = (f["attitude/psi-rad"] + math.pi) % (2 * math.pi) - math.pi
            conn.mav.attitude_send(
                boot_ms, f["attitude/phi-rad"], f["attitude/theta-rad"], yaw,
                f["velocities/p-rad_sec"], f["velocities/q-rad_sec"], f["velocities/r-rad_sec"],
            )  # fmt: skip
        elif name == "VFR_HUD":
            throttle = round(100 * max(0.0, min(1.0, f["fcs/throttle-cmd-norm"])))
            conn.mav.vfr_hud_send(
                airspeed, f["velocities/vg-fps"] * FT, round(psi_deg) % 360, throttle, self.x8.altitude,
                -f["velocities/v-down-fps"] * FT,
            )  # fmt: skip
        elif name == "NAV_CONTROLLER_OUTPUT":
            _, v_d = self.setpoints()
            # aspd_error in cm/s, as ArduPlane sends it (GCS_MAVLINK_Plane::send_nav_controller_output:
            # `plane.airspeed_error * 100`, "incorrect units; see PR#7933"), although the message says m/s
            conn.mav.nav_controller_output_send(
                math.degrees(self.nav_roll), f["attitude/theta-deg"], round(psi_deg), round(psi_deg), 0,
                self.altitude_setpoint - self.x8.altitude, 100.0 * (v_d - airspeed), 0.0,
            )  # fmt: skip
        elif name == "WIND":
            n, e = f["atmosphere/wind-north-fps"] * FT, f["atmosphere/wind-east-fps"] * FT
            frm = math.degrees(math.atan2(-e, -n)) % 360.0 if (n or e) else 0.0
            conn.mav.wind_send(frm, math.hypot(n, e), -f["atmosphere/wind-down-fps"] * FT)


def _refuse_unsigned(mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: nothing unsigned is accepted on a signed link."""
    return False


__all__ = ["MODES", "STREAM_RATES", "SimVehicle", "VehicleParams", "euler_roll", "require_pymavlink"]
