"""JSBSim X8s that speak MAVLink (fwflock.mavlink.vehicle, fwflock.mavlink.sitl, ``fwflock sitl``).

Each test drives a vehicle in-process, stepping it as fast as it goes, with a pymavlink client on an
ephemeral loopback port.
"""

import json
import math
import socket
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("jsbsim")

from fwflock.cli import main
from fwflock.highfi.uav import X8, LocalFrame
from fwflock.mavlink.sitl import free_ports
from fwflock.mavlink.vehicle import MODES, SimVehicle, require_pymavlink

mavutil = require_pymavlink()
mav = mavutil.mavlink
KEY = bytes(range(32))
ROLL_ONLY = 0b00000110  # SET_ATTITUDE_TARGET type_mask: ignore pitch and yaw rates; attitude used


def free_port(span: int = 1) -> int:
    """A UDP port with ``span`` free ports from it on loopback."""
    return free_ports("127.0.0.1", span)


class Client:
    """A pymavlink client (a GCS, system 255) and the vehicle it talks to, stepped together."""

    def __init__(self, vehicle: SimVehicle, port: int, key: bytes | None = None, sysid: int = 255) -> None:
        self.v = vehicle
        self.c = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190, dialect="ardupilotmega"
        )
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True)
        self.inbox: list = []
        self.c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def run(self, seconds: float) -> list:
        """Step the vehicle ``seconds`` of simulated time; the messages received meanwhile."""
        got = []
        for _ in range(round(seconds / self.v.x8.fdm.get_delta_t())):
            self.v.step()
            while (m := self.c.recv_msg()) is not None:
                m.seen = (self.v.x8.state(), self.v.x8.altitude, self.v.time)  # the truth when it arrived
                got.append(m)
        self.inbox += got
        return got

    def last(self, kind: str, seconds: float = 1.5):
        msgs = [m for m in self.run(seconds) if m.get_type() == kind]
        assert msgs, f"no {kind} in {seconds} s"
        return msgs[-1]

    def ack(self, command: int, seconds: float = 0.2):
        acks = [m for m in self.run(seconds) if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no COMMAND_ACK for {command}"
        return acks[-1].result

    def roll(self, deg: float, type_mask: int = ROLL_ONLY, q=None) -> None:
        r = math.radians(deg)
        q = q or [math.cos(r / 2), math.sin(r / 2), 0.0, 0.0]
        self.c.mav.set_attitude_target_send(0, self.v.sysid, 1, type_mask, q, 0, 0, 0, 0.5)

    def set_mode(self, name: str) -> None:
        custom = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.c.mav.command_long_send(self.v.sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0, custom, MODES[name], 0, 0, 0, 0, 0)


@pytest.fixture
def flying():
    """A follower-like X8 in GUIDED at 15 m/s, as vehicle 2, and a client on its port."""
    made = []

    def make(key: bytes | None = None, client_key: bytes | None = None, mode: str = "GUIDED"):
        port = free_port()
        frame = LocalFrame()
        v = SimVehicle(X8(frame, 30.0, -20.0, 0.3, 15.0), 2, [f"udpin:127.0.0.1:{port}"], mode, signing_key=key)
        made.append(v)
        c = Client(v, port, client_key)
        made.append(c.c)
        return v, c, frame

    yield make
    for m in made:
        m.close()


def test_heartbeat_and_position_decode_to_the_x8(flying):
    _, c, frame = flying()
    hb = c.last("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 15)
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_srcSystem() == 2 and hb.get_srcComponent() == 1
    kinds = {m.get_type() for m in c.inbox}
    assert {"SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "NAV_CONTROLLER_OUTPUT"} <= kinds
    for _ in range(2):
        pos = c.last("GLOBAL_POSITION_INT", 1.0)
        x, y = frame.to_xy(math.radians(pos.lat * 1e-7), math.radians(pos.lon * 1e-7))
        (sx, sy, _, _, speed), alt, t = pos.seen
        assert math.hypot(x - sx, y - sy) < 1.0
        assert abs(pos.alt / 1000 - alt) < 0.01
        assert abs(math.hypot(pos.vx, pos.vy) / 100 - speed) < 2.0
        assert pos.time_boot_ms == pytest.approx(t * 1000, abs=1)  # simulated time
    # the streams come at ArduPlane's default 1 Hz
    n = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in c.run(3.0))
    assert n == 3


def test_mode_change_is_acknowledged_and_shown(flying):
    v, c, _ = flying()
    c.set_mode("LOITER")
    assert c.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED
    assert c.last("HEARTBEAT").custom_mode == MODES["LOITER"]
    c.c.mav.set_mode_send(2, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES["FBWA"])
    assert c.ack(11) == mav.MAV_RESULT_ACCEPTED  # SET_MODE is acknowledged with its message id
    assert c.last("HEARTBEAT").custom_mode == MODES["FBWA"]
    c.c.mav.set_mode_send(2, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)  # no such mode
    assert c.ack(11) == mav.MAV_RESULT_FAILED
    assert v.mode == MODES["FBWA"] and v.counts["invalid"] == 1


def test_guided_roll_is_flown_then_times_out_to_a_loiter(flying):
    v, c, _ = flying()
    for _ in range(8):  # 2 Hz for 4 s
        c.roll(20.0)
        c.run(0.5)
    phi = math.degrees(v.x8.state()[3])
    assert phi == pytest.approx(20.0, abs=3.0)
    assert c.last("NAV_CONTROLLER_OUTPUT", 1.0).nav_roll == pytest.approx(20.0, abs=0.5)
    c.run(v.params.guided_timeout + 1.0)  # no more commands: the forced roll expires
    assert not v.guided_roll_active()
    assert v.nav_roll == pytest.approx(v.loiter_roll(), abs=1e-3) and math.degrees(v.nav_roll) > 15
    c.roll(-25.0)
    c.run(0.1)
    assert math.degrees(v.nav_roll) == pytest.approx(-25.0, abs=0.01)
    c.roll(80.0)  # beyond ROLL_LIMIT_DEG: clamped
    c.run(0.1)
    assert math.degrees(v.nav_roll) == pytest.approx(v.params.roll_limit_deg)


def test_attitude_target_outside_guided_is_ignored(flying):
    v, c, _ = flying(mode="FBWA")
    for _ in range(4):
        c.roll(20.0)
        c.run(0.5)
    assert abs(math.degrees(v.x8.state()[3])) < 3.0 and v.nav_roll == 0.0
    assert v.counts["not_guided"] == 4
    assert c.last("SYS_STATUS").errors_count2 == 4


def test_change_speed_is_acknowledged_and_flown(flying):
    v, c, _ = flying()
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 17.0, -1, 0, 0, 0, 0)
    assert c.ack(mav.MAV_CMD_DO_CHANGE_SPEED) == mav.MAV_RESULT_ACCEPTED
    c.run(8.0)
    assert v.x8.state()[4] == pytest.approx(17.0, abs=0.5)
    assert c.last("VFR_HUD").airspeed == pytest.approx(17.0, abs=0.5)
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 30.0, -1, 0, 0, 0, 0)  # > AIRSPEED_MAX
    assert c.ack(mav.MAV_CMD_DO_CHANGE_SPEED) == mav.MAV_RESULT_FAILED
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 13.0, 0, 0, 0, 0, 0)
    assert c.ack(mav.MAV_CMD_GUIDED_CHANGE_SPEED) == mav.MAV_RESULT_ACCEPTED
    assert v.target_airspeed == 13.0
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 11.0, 0, 0, 0, 0, 0)  # < AIRSPEED_MIN
    assert c.ack(mav.MAV_CMD_GUIDED_CHANGE_SPEED) == mav.MAV_RESULT_DENIED
    c.set_mode("LOITER")
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 14.0, 0, 0, 0, 0, 0)
    assert c.ack(mav.MAV_CMD_GUIDED_CHANGE_SPEED) == mav.MAV_RESULT_FAILED  # GUIDED only
    assert v.target_airspeed == 13.0 and v.counts["invalid"] == 2


def test_nan_values_are_counted_and_ignored(flying):
    v, c, _ = flying()
    c.roll(0.0, q=[math.nan, 0.0, 0.0, 0.0])
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 0, math.nan, -1, 0, 0, 0, 0)
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, math.nan, 0, 0, 0, 0, 0)
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_DO_SET_MODE, 0, math.nan, math.nan, 0, 0, 0, 0, 0)
    c.run(0.5)
    assert v.counts["invalid"] == 4
    assert v.forced_roll == 0.0 and v.target_airspeed == 15.0 and v.mode == MODES["GUIDED"]
    assert c.last("SYS_STATUS").errors_count1 == 4


def test_signing_refuses_unsigned_and_wrongly_signed_commands(flying):
    v, good, _ = flying(key=KEY, client_key=KEY)
    hb = good.last("HEARTBEAT")
    assert hb.get_signed() and good.c.mav.signing.badsig_count == 0
    port = v.endpoints[0].conn.port.getsockname()[1]
    unsigned = Client(v, port)
    wrong = Client(v, port, key=bytes(32))
    try:
        for c in (unsigned, wrong):
            c.roll(20.0)
            c.run(0.2)
        assert v.forced_roll == 0.0 and v.counts["refused"] >= 4  # each one's HEARTBEAT and roll
        good.roll(20.0)
        good.run(0.2)
        assert v.forced_roll == pytest.approx(math.radians(20.0), abs=1e-6)
    finally:
        unsigned.c.close()
        wrong.c.close()


def test_sitl_cli_writes_its_files(tmp_path, capsys):
    base = free_port(6)
    out = tmp_path / "sitl"
    code = main(["sitl", "--followers", "2", "--duration", "3", "--speedup", "20", "--base-port", str(base),
                 "--no-wait", "--out", str(out)])  # fmt: skip
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert sum(line.startswith("vehicle ") for line in lines) == 3
    doc = json.loads((out / "vehicles.json").read_text())
    assert [(r["sysid"], r["role"]) for r in doc["vehicles"]] == [(1, "leader"), (2, "follower"), (3, "follower")]
    assert doc["vehicles"][1]["endpoints"] == {
        "companion": f"udpout:127.0.0.1:{base + 2}",
        "gcs": f"udpout:127.0.0.1:{base + 3}",
    }
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    swarm = tomllib.loads((out / "swarm.toml").read_text())
    assert [v["sysid"] for v in swarm["vehicle"]] == [1, 2, 3] and "signing_key" not in swarm
    assert swarm["vehicle"][0]["companion"] == f"udpout:127.0.0.1:{base}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["duration"] == pytest.approx(3.0) and summary["min_distance"] > 5.0
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 31


def test_sitl_bad_input_is_one_line(tmp_path, capsys):
    base = free_port(4)
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", base + 1))
    short_key = tmp_path / "key"
    short_key.write_bytes(b"too short")
    try:
        cases = [
            ["--base-port", str(base)],  # vehicle 1's gcs port is held
            ["--base-port", str(base), "--signing-key", str(short_key)],
            ["--base-port", str(base), "--followers", "0"],
            ["--base-port", str(base), "--followers", "11"],
        ]
        for extra in cases:
            code = main(["sitl", "--followers", "1", "--duration", "1", *extra, "--out", str(tmp_path / "o")])
            err = capsys.readouterr().err
            assert code == 2 and len(err.strip().splitlines()) == 1, (extra, err)
        code = main(["sitl", "--leader", "pilot", "--base-port", str(base + 2), "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip()
        assert code == 2 and err == "fwflock: error: --leader must be one of program, guided (got 'pilot')", err
        assert not (tmp_path / "o").exists()
    finally:
        holder.close()


def test_message_interval_sets_a_stream_rate_and_params_are_read(flying):
    _, c, _ = flying()
    pos_id = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, pos_id, 100_000, 0, 0, 0, 0, 0)
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL) == mav.MAV_RESULT_ACCEPTED
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in c.run(2.0)) == 20  # 10 Hz
    c.c.mav.command_long_send(2, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, pos_id, -1, 0, 0, 0, 0, 0)
    c.run(0.1)
    assert not any(m.get_type() == "GLOBAL_POSITION_INT" for m in c.run(2.0))  # off
    c.c.mav.param_request_read_send(2, 1, b"GUIDED_TIMEOUT", -1)
    params = [m for m in c.run(0.1) if m.get_type() == "PARAM_VALUE"]
    assert [(p.param_id, p.param_value) for p in params] == [("GUIDED_TIMEOUT", 3.0)]


def test_sitl_holds_its_clock_until_every_companion_endpoint_is_heard(tmp_path):
    """As ArduPilot's SITL waits for its first connection: no simulated time passes before each vehicle's
    companion endpoint has heard from a client; then the flight runs and is scored as fwflock highfi scores."""
    import threading

    from fwflock.config import HighFiConfig
    from fwflock.mavlink.sitl import SitlConfig, run_sitl

    base = free_port(6)
    cfg = SitlConfig(followers=2, duration=2.0, speedup=50.0, base_port=base)
    done: dict = {}
    lines: list[str] = []
    run = threading.Thread(
        target=lambda: done.update(run_sitl(cfg, HighFiConfig(followers=2), tmp_path / "o", log=lines.append))
    )
    run.start()
    clients = []
    try:
        for _ in range(300):  # the ports are bound once it says it waits
            if lines and lines[-1].startswith("waiting"):
                break
            run.join(0.05)
        for sysid in (1, 2, 3):
            if sysid == 3:
                run.join(1.0)  # two of three heard: still waiting
                assert run.is_alive() and not (tmp_path / "o" / "summary.json").exists()
            c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{cfg.ports(sysid)[0]}", source_system=200 + sysid)
            c.mav.heartbeat_send(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            clients.append(c)
        run.join(30.0)
        assert not run.is_alive()
    finally:
        for c in clients:
            c.close()
    assert any(line.startswith("waiting for a companion on vehicles 1, 2, 3") for line in lines)
    assert done["duration"] == pytest.approx(2.0)
    score = done["score"]
    assert score["steps"] == 2 and math.isfinite(score["reward"]) and score["mean_rho"] > 0


def test_mavproxy_connects_and_sees_the_mode_and_position(tmp_path):
    """A standard ground station: MAVProxy, non-interactive, on a vehicle's ground-station endpoint,
    sees the vehicle, its mode (printed) and its position (in the telemetry log MAVProxy writes)."""
    import shutil
    import subprocess
    import threading

    pytest.importorskip("MAVProxy")
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    port = free_port()
    v = SimVehicle(X8(LocalFrame(), 30.0, -20.0, 0.3, 15.0), 2, [f"udpin:127.0.0.1:{port}"], "GUIDED")
    stop = threading.Event()

    def fly():  # real time, as a ground station expects
        t0 = time.monotonic()
        while not stop.is_set():
            if v.time < time.monotonic() - t0:
                v.step()
            else:
                time.sleep(0.002)

    flier = threading.Thread(target=fly, daemon=True)
    flier.start()
    proc = subprocess.Popen(
        [sys.executable, exe, f"--master=udpout:127.0.0.1:{port}", "--non-interactive"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    seen: list[str] = []
    try:
        reader = threading.Thread(target=lambda: seen.extend(iter(proc.stdout.readline, "")), daemon=True)
        reader.start()
        end = time.monotonic() + 30
        while time.monotonic() < end and not any("Mode GUIDED" in line for line in seen):
            time.sleep(0.1)
        time.sleep(1.5)  # a position or two more into its log
    finally:
        proc.terminate()
        proc.wait(10)
        stop.set()
        flier.join(2)
        v.close()
    text = "".join(seen)
    assert "Detected vehicle 2:1" in text and "online system 2" in text and "Mode GUIDED" in text, text
    assert "fence breach" not in text
    log = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"), dialect="ardupilotmega")
    positions = []
    while (m := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        positions.append(m)
    assert positions and positions[-1].get_srcSystem() == 2
    lat0, lon0 = math.degrees(LocalFrame().lat0), math.degrees(LocalFrame().lon0)
    assert abs(positions[-1].lat * 1e-7 - lat0) < 0.01 and abs(positions[-1].lon * 1e-7 - lon0) < 0.01


def test_the_hub_carries_every_vehicle_and_routes_commands_by_system_id():
    from fwflock.config import HighFiConfig
    from fwflock.mavlink.sitl import SitlConfig, build_squad

    cfg = SitlConfig(followers=2, base_port=free_port(7), hub=True)
    vehicles, _, _ = build_squad(cfg, HighFiConfig(followers=2), None)
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{cfg.hub_port}", source_system=255, dialect="ardupilotmega")
    try:
        c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        def run(seconds: float) -> list:
            got = []
            for _ in range(round(seconds / vehicles[0].x8.fdm.get_delta_t())):
                for v in vehicles:
                    v.step()
                while (m := c.recv_msg()) is not None:
                    got.append(m)
            return got

        beats = {m.get_srcSystem(): m.custom_mode for m in run(1.5) if m.get_type() == "HEARTBEAT"}
        assert beats == {1: MODES["AUTO"], 2: MODES["GUIDED"], 3: MODES["GUIDED"]}  # one link, three vehicles
        r = math.radians(-20)
        c.mav.set_attitude_target_send(0, 3, 1, ROLL_ONLY, [math.cos(r / 2), math.sin(r / 2), 0, 0], 0, 0, 0, 0.5)
        run(0.5)
        assert vehicles[2].forced_roll == pytest.approx(r) and vehicles[1].forced_roll == 0.0  # only vehicle 3
        assert vehicles[2].x8.state()[3] < math.radians(-5)
    finally:
        c.close()
        for v in vehicles:
            v.close()
