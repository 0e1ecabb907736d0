"""One Skywalker X8 in JSBSim with its autopilot, in fwflock's flat frame.

The aircraft (``aircraft/x8``) and its autopilot (``aircraft/x8/Systems/fwflock_autopilot.xml``)
are JSBSim XML shipped with the package. The autopilot runs inside JSBSim at every integration
step: roll-angle hold through the elevons, airspeed hold through the throttle, and altitude hold
through pitch. Python only writes the setpoints and reads the state.

Frames: JSBSim flies over the WGS84 ellipsoid; positions are mapped to a local flat frame at a
shared origin with x pointing north and y pointing west, and the heading is psi = -psi_true. In
that frame eq. (1)'s ``dx/dt = v cos(psi)``, ``dy/dt = v sin(psi)`` and ``dpsi/dt = -(g/v) tan(phi)``
hold with JSBSim's roll angle phi (right wing down positive), so the policy sees what it was
trained on.
"""

from __future__ import annotations

import math
from pathlib import Path

from fwflock.config import ConfigError

ROOT = Path(__file__).resolve().parent
FT = 0.3048
KT = 0.514444
A_WGS84 = 6378137.0
E2_WGS84 = 6.69437999014e-3
TURBULENCE_SEVERITY = {"none": 0, "light": 3, "moderate": 4, "severe": 6}
"""MIL-HDBK-1797 probability-of-exceedance index (JSBSim's ``turbulence/milspec/severity``)."""
TURBULENCE_WIND20 = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
"""Wind speed at 20 ft [kt] for the low-altitude Dryden model, per MIL-F-8785C's light/moderate/severe."""


def require_jsbsim():
    """The ``jsbsim`` module, quiet, or a one-line ConfigError that says how to install it."""
    try:
        import jsbsim
    except ImportError as e:
        raise ConfigError("the high-fidelity test needs JSBSim: pip install 'fwflock[highfi]'") from e
    jsbsim.FGJSBBase().debug_lvl = 0  # no start-up banner
    return jsbsim


class LocalFrame:
    """Latitude/longitude <-> the flat (north, west) frame around an origin, on the WGS84 ellipsoid."""

    def __init__(self, lat0_deg: float = 47.0, lon0_deg: float = 8.0) -> None:
        self.lat0, self.lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
        s = math.sin(self.lat0)
        w = math.sqrt(1 - E2_WGS84 * s * s)
        self.m = A_WGS84 * (1 - E2_WGS84) / w**3  # meridian radius of curvature
        self.n = A_WGS84 / w  # prime-vertical radius of curvature

    def to_xy(self, lat_rad: float, lon_rad: float) -> tuple[float, float]:
        north = (lat_rad - self.lat0) * self.m
        east = (lon_rad - self.lon0) * self.n * math.cos(self.lat0)
        return north, -east

    def to_latlon(self, x: float, y: float) -> tuple[float, float]:
        """Degrees."""
        lat = self.lat0 + x / self.m
        lon = self.lon0 - y / (self.n * math.cos(self.lat0))
        return math.degrees(lat), math.degrees(lon)


class X8:
    """One X8 with its autopilot.

    Args:
        frame: the shared local frame.
        x, y, psi: initial position [m] and heading [rad] in fwflock's frame.
        v: initial true airspeed [m/s].
        altitude: altitude [m] (also the altitude-hold setpoint).
        rate: JSBSim integration rate [Hz].
        wind_speed, wind_from: steady wind [m/s], direction it blows from [deg from north].
        wind_ramp: seconds over which that wind rises from 0 (0: at once).
        turbulence: none, light, moderate or severe (Dryden, MIL-F-8785C).
        seed: seed (>= 0) of JSBSim's random generators (turbulence).
    """

    def __init__(
        self,
        frame: LocalFrame,
        x: float,
        y: float,
        psi: float,
        v: float,
        altitude: float = 100.0,
        rate: float = 100.0,
        wind_speed: float = 0.0,
        wind_from: float = 0.0,
        turbulence: str = "none",
        seed: int = 0,
        wind_ramp: float = 0.0,
    ) -> None:
        jsbsim = require_jsbsim()
        self.frame = frame
        fdm = jsbsim.FGFDMExec(str(ROOT), None)
        fdm.set_debug_level(0)
        fdm.disable_output()
        if not fdm.load_model("x8"):
            raise RuntimeError(f"JSBSim could not load the X8 model from {ROOT}")
        fdm.set_dt(1.0 / rate)
        lat, lon = frame.to_latlon(x, y)
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/h-sl-ft"] = altitude / FT
        fdm["ic/psi-true-deg"] = math.degrees(-psi) % 360.0
        fdm["ic/vt-fps"] = v / FT
        fdm["ic/phi-deg"] = 0.0
        fdm["ic/gamma-deg"] = 0.0
        # JSBSim seeds C's srand(), where 0 and 1 give the same sequence: shift to >= 1.
        fdm["simulation/randomseed"] = int(seed) + 1
        fdm["atmosphere/randomseed"] = int(seed) + 1  # the turbulence generator has its own seed
        if not fdm.run_ic():
            raise RuntimeError("JSBSim failed to initialise the X8")
        self.fdm = fdm
        self.trim(v, altitude)
        self.set_setpoints(0.0, v, altitude)
        # Wind and turbulence start after the still-air trim (run_ic() and the trim reset the wind to
        # the initial condition's, which keeps the ground speed, not the airspeed): at t = 0 the
        # airspeed steps by the wind's component along the heading, and the autopilot recovers
        # within a few seconds (a gust at the start; see README).
        to = math.radians(wind_from + 180.0)  # the air moves toward this direction
        self.wind_ned = (wind_speed * math.cos(to) / FT, wind_speed * math.sin(to) / FT)  # [ft/s]
        self.wind_ramp = wind_ramp
        self._set_wind(0.0 if wind_ramp > 0 else 1.0)
        if turbulence != "none":
            fdm["atmosphere/turb-type"] = 3  # Milspec (Dryden)
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = TURBULENCE_WIND20[turbulence] * KT / FT
            fdm["atmosphere/turbulence/milspec/severity"] = TURBULENCE_SEVERITY[turbulence]
        else:
            fdm["atmosphere/turb-type"] = 0

    def trim(self, v: float, altitude: float) -> None:
        """Level-flight trim at airspeed ``v``; seeds the autopilot's elevator and throttle bias."""
        fdm = self.fdm
        fdm["fcs/throttle-cmd-norm"] = 0.5
        try:
            fdm["simulation/do_simple_trim"] = 1
            self.trimmed = True
        except RuntimeError:  # trim did not converge: the autopilot integrators take over
            self.trimmed = False
        fdm["ap/elevator-trim"] = fdm["fcs/elevator-cmd-norm"]
        fdm["ap/throttle-trim"] = fdm["fcs/throttle-cmd-norm"]
        fdm["ap/enabled"] = 1
        fdm["ap/integrator-trigger"] = 0

    def set_setpoints(self, phi_d: float, v_d: float, altitude: float | None = None) -> None:
        """Roll [rad], true airspeed [m/s] and, optionally, altitude [m] for the autopilot to hold."""
        self.fdm["ap/roll-setpoint-rad"] = phi_d
        self.fdm["ap/airspeed-setpoint-fps"] = v_d / FT
        if altitude is not None:
            self.fdm["ap/altitude-setpoint-ft"] = altitude / FT

    def _set_wind(self, share: float) -> None:
        """The steady wind at ``share`` of its speed."""
        self.fdm["atmosphere/wind-north-fps"] = share * self.wind_ned[0]
        self.fdm["atmosphere/wind-east-fps"] = share * self.wind_ned[1]

    def run(self, seconds: float) -> None:
        """Advance JSBSim by ``seconds`` (a whole number of integration steps)."""
        fdm = self.fdm
        for _ in range(round(seconds / fdm.get_delta_t())):
            if self.wind_ramp > 0 and (t := self.time) <= self.wind_ramp:
                self._set_wind(min(1.0, t / self.wind_ramp))
            fdm.run()

    def state(self) -> tuple[float, float, float, float, float]:
        """(x, y, psi, phi, v) in fwflock's frame: [m], [m], [rad], [rad], true airspeed [m/s]."""
        f = self.fdm
        x, y = self.frame.to_xy(f["position/lat-geod-rad"], f["position/long-gc-rad"])
        psi = -f["attitude/psi-rad"]
        psi = (psi + math.pi) % (2 * math.pi) - math.pi
        return x, y, psi, f["attitude/phi-rad"], f["velocities/vt-fps"] * FT

    def drift(self) -> tuple[float, float]:
        """(x, y) [m/s] in fwflock's frame: the ground velocity the aircraft reports less its true
        airspeed along its heading, the wind it flies in as its autopilot would estimate it (sideslip
        included)."""
        f = self.fdm
        psi, v = -f["attitude/psi-rad"], f["velocities/vt-fps"] * FT
        vx, vy = f["velocities/v-north-fps"] * FT, -f["velocities/v-east-fps"] * FT
        return vx - v * math.cos(psi), vy - v * math.sin(psi)

    @property
    def altitude(self) -> float:
        return self.fdm["position/h-sl-ft"] * FT

    @property
    def time(self) -> float:
        return self.fdm["simulation/sim-time-sec"]


__all__ = ["ROOT", "X8", "LocalFrame"]
