"""The station on a MAVLink squad (``fwflock gcs --backend mavlink``, :mod:`fwflock.gcs.mavlink`).

Each test flies ``fwflock sitl`` in a process of its own at 10x, as a user does, and connects the
station to the vehicles' ground-station endpoints from ``vehicles.json``.
"""

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("jsbsim")

from fwflock.cli import main
from fwflock.config import ConfigError, GcsConfig
from fwflock.gcs import mavlink as station_mavlink
from fwflock.gcs.mavlink import MavlinkFlight
from fwflock.mavlink.sitl import free_ports

SPEEDUP = 10


@pytest.fixture()
def sitl(tmp_path):
    """Start ``fwflock sitl --leader LEADER``; yields a function that returns its vehicles.json."""
    procs = []

    def start(leader: str, followers: int = 2, duration: float = 80.0) -> Path:
        out = tmp_path / f"sitl-{leader}"
        base = free_ports("127.0.0.1", 2 * (followers + 1))
        cmd = [sys.executable, "-m", "fwflock.cli", "sitl", "--followers", str(followers), "--speedup", str(SPEEDUP),
               "--duration", str(duration), "--leader", leader, "--no-wait", "--base-port", str(base),
               "--out", str(out)]  # fmt: skip
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        until = time.monotonic() + 60
        while not (out / "vehicles.json").exists():
            assert procs[-1].poll() is None, procs[-1].communicate()
            assert time.monotonic() < until, "fwflock sitl wrote no vehicles.json"
            time.sleep(0.1)
        return out / "vehicles.json"

    yield start
    for p in procs:
        p.terminate()
        p.wait(timeout=30)


def _fly(flight: MavlinkFlight, seconds: float) -> None:
    """Step the station ``seconds`` of the vehicles' time, at their pace."""
    for _ in range(round(seconds)):
        time.sleep(flight.world.dt / SPEEDUP)
        flight.step()


def _config() -> GcsConfig:
    return GcsConfig(followers=0, backend="mavlink", time_factor=float(SPEEDUP))


def test_station_flies_a_guided_leader_and_shows_the_followers(sitl, capsys):
    flight = MavlinkFlight(sitl("guided"), _config())
    try:
        _fly(flight, 3)
        assert flight.ids() == [0, 1] and "leader in GUIDED" in flight.links_text()
        flight.set_command(roll=math.radians(20), airspeed=16.0)
        _fly(flight, 12)
        t = flight.leader.t
        assert math.degrees(t.roll) == pytest.approx(20, abs=2.5) and t.airspeed == pytest.approx(16, abs=0.5)
        assert math.degrees(flight.positions()[0, 3]) == pytest.approx(20, abs=2.5)  # the recorded state too
        assert flight.sent["SET_ATTITUDE_TARGET"] >= 12 and flight.speed == [16.0, 1, True]  # acknowledged at once
        flight.set_command(roll=0.0)
        _fly(flight, 6)
        assert abs(math.degrees(flight.leader.t.roll)) < 2.5
        csv = "".join(flight.csv_chunks())
        assert len(csv.splitlines()) == 1 + 3 * (flight.t + 1)  # header, then leader and 2 followers each step
        summary = flight.summary()
        assert summary["backend"] == "mavlink" and summary["modes"] == {"1": "GUIDED", "2": "GUIDED", "3": "GUIDED"}
        with pytest.raises(ConfigError, match="adding a follower is not available with --backend mavlink"):
            flight.join()
        with pytest.raises(ConfigError, match="reset is not available"):
            flight.reset()

        def broken(*args):
            raise OSError(101, "Network is unreachable")

        flight.leader.send_roll = broken
        flight.step()  # the engine flies on
        assert "gcs: leader 1: cannot send to the leader (Network is unreachable)" in capsys.readouterr().out
    finally:
        flight.finish()


def test_station_never_commands_a_leader_that_is_not_in_guided(sitl):
    flight = MavlinkFlight(sitl("program"), _config())
    try:
        flight.set_command(roll=math.radians(25), airspeed=17.0)
        _fly(flight, 6)
        assert flight.sent == {} and "leader in AUTO: not commanded" in flight.links_text()
        assert flight.ids() == [0, 1]
    finally:
        flight.finish()


def test_page_on_a_mavlink_squad_refuses_clock_and_squad_commands(sitl):
    from test_gcs import _client

    flight = MavlinkFlight(sitl("guided"), _config())
    with _client(flight) as client, client.websocket_connect("/ws") as ws:
        hello = ws.receive_json()
        assert hello["backend"] == "mavlink"
        for message, needle in [
            ({"type": "pause", "paused": True}, "the vehicles keep their own clock"),
            ({"type": "time_factor", "value": 1}, "the vehicles keep their own clock"),
            ({"type": "join"}, "adding a follower is not available"),
            ({"type": "controller", "name": "rule"}, "switching the followers' controller is not available"),
        ]:
            ws.send_json(message)
            for _ in range(200):
                m = ws.receive_json()
                if m["type"] == "error":
                    break
            assert needle in m["message"], (message, m)
        ws.send_json({"type": "setpoint", "roll_deg": -15})
        for _ in range(400):
            m = ws.receive_json()
            if m["type"] == "state" and m["leader"][3] < math.radians(-12):
                break
        assert m["leader"][3] < math.radians(-12) and m["links"].startswith("MAVLink: leader in GUIDED"), m


def test_cli_mavlink_backend_bad_input_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(station_mavlink, "CONNECT_S", 0.3)
    port = free_ports("127.0.0.1", 2)
    good = {"vehicles": [{"sysid": 1, "role": "leader", "endpoints": {"gcs": f"udpout:127.0.0.1:{port}"}}],
            "speedup": 1.0}  # fmt: skip
    files = {}
    for name, doc in [("nobody", good), ("signing", {**good, "signing": True}), ("fast", {**good, "speedup": 3}),
                      ("broken", {"vehicles": [{"sysid": 1}]})]:  # fmt: skip
        files[name] = tmp_path / f"{name}.json"
        files[name].write_text(json.dumps(doc))
    for args, needle in [
        ([], "--backend mavlink needs --vehicles FILE"),
        (["--vehicles", str(tmp_path / "missing.json")], "cannot read it"),
        (["--vehicles", str(files["broken"])], "vehicle 1 needs sysid"),
        (["--vehicles", str(files["signing"])], "give --signing-key FILE"),
        (["--vehicles", str(files["fast"])], "speedup 3; the station keeps pace at 1, 2, 5, 10 only"),
        (["--vehicles", str(files["nobody"])], "no HEARTBEAT from the leader"),
        (["--vehicles", str(files["nobody"]), "--shield"], "the shield and the links are the companions'"),
    ]:
        assert main(["gcs", "--backend", "mavlink", "--no-record", "--port", "8795", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, (args, err)
    assert main(["gcs", "--vehicles", str(files["nobody"]), "--no-record"]) == 2
    assert "--vehicles is for --backend mavlink" in capsys.readouterr().err


def test_the_page_flies_the_mavlink_leader_in_a_real_browser(sitl):
    """Browser, station, MAVLink, JSBSim and back: the stick's roll shows in the leader's telemetry."""
    pytest.importorskip("playwright", reason="needs Playwright: pip install 'fwflock[gcs,dev]'")
    from playwright.sync_api import sync_playwright

    from fwflock.gcs.uvicorn_host import BackgroundServer, chromium_path

    if chromium_path() is None:
        pytest.skip("needs a Chromium; none found (apt-get install chromium)")
    flight = MavlinkFlight(sitl("guided"), _config())
    with BackgroundServer(flight) as server, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(server.url)
        page.wait_for_function("() => window.gcs && window.gcs.last && window.gcs.last.followers.length === 2")
        assert "MAVLink: leader in GUIDED" in page.inner_text("#squad")
        for hidden in ("#join", "#reset", "#pause", "#time-factor", "#controller"):
            assert not page.is_visible(hidden), hidden
        page.locator("#map").click()
        for _ in range(3):
            page.keyboard.press("ArrowRight")  # 5 degrees each
        page.wait_for_function("() => window.gcs.last.command[0] === 15")
        page.wait_for_function("() => window.gcs.last.leader[3] > 12 * Math.PI / 180", timeout=20_000)
        browser.close()
    assert not errors, errors
    assert flight.sent["SET_ATTITUDE_TARGET"] > 0
