"""The ground control station: the live flight, the WebSocket protocol and the CLI (no browser here)."""

import json
import math
import sys
import time

import numpy as np
import pytest
import torch
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from fwflock.cli import main
from fwflock.config import ConfigError, GcsConfig, ScenarioConfig
from fwflock.eval.rollout import csv_step
from fwflock.gcs.access import Access
from fwflock.gcs.live import LiveFlight
from fwflock.gcs.server import create_app

TOKEN = "t" * 43
ORIGIN = "http://testserver"  # the TestClient's own origin
ACCESS = Access.for_server("testserver", 80, TOKEN, allow_origins=[ORIGIN])


def _flight(**kw) -> LiveFlight:
    return LiveFlight(kw.pop("checkpoint", "rule"), GcsConfig(**{"followers": 3, **kw}), seed=1)


def _message(ws, kind: str, where=lambda m: True, limit=400) -> dict:
    """The next message of type ``kind`` that satisfies ``where``."""
    for _ in range(limit):
        m = ws.receive_json()
        if m["type"] == kind and where(m):
            return m
    raise AssertionError(f"no {kind} message")


def _state(ws, where=lambda m: True, limit=400):
    """The next state frame that satisfies ``where`` (errors along the way are returned too)."""
    for _ in range(limit):
        m = ws.receive_json()
        if m["type"] == "error" or (m["type"] == "state" and where(m)):
            return m
    raise AssertionError("no such frame")


def test_followers_join_around_the_leader_and_leave_last_in_first_out():
    f = _flight(max_followers=5)
    sc = ScenarioConfig()
    assert f.ids() == [0, 1, 2]
    assert f.join() == 3 and f.join() == 4
    with pytest.raises(ConfigError, match="at most 5 followers"):
        f.join()
    pos = f.positions()
    rho = np.hypot(pos[1:, 0] - pos[0, 0], pos[1:, 1] - pos[0, 1])
    assert ((rho >= sc.init_radius_min - 1e-4) & (rho <= sc.init_radius_max + 1e-4)).all()
    assert f.leave() == 4 and f.leave(1) == 1 and f.ids() == [0, 2, 3]
    with pytest.raises(ConfigError, match="no follower 1"):
        f.leave(1)
    assert f.join() == 1  # the first free slot again


def test_the_leader_tracks_the_operators_setpoints_and_the_record_matches_the_squad(tmp_path):
    f = _flight()
    f.set_command(roll=math.radians(20), airspeed=17.0)
    f.step()
    phi, v = f.positions()[0, 3], f.positions()[0, 4]
    # eq. (1)'s first-order lags over dt = 1 s: 1 - exp(-1/0.5) and 1 - exp(-1/1) of the step
    assert phi == pytest.approx(math.radians(20) * (1 - math.exp(-2)), rel=2e-3)
    assert v == pytest.approx(15.0 + 2.0 * (1 - math.exp(-1)), rel=2e-3)
    f.join()
    f.step()
    f.leave(0)
    f.step()
    fl = f.flight()
    assert fl.states.shape == (4, 21, 5) and fl.reward.shape == (3, 20)
    assert fl.active[:, :4].tolist() == [
        [True, True, True, False],
        [True, True, True, True],
        [False, True, True, True],
        [False, True, True, True],
    ]
    fl.write_csv(tmp_path / "t.csv")
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert lines[0] == "step,uav,role,active,x,y,psi,phi,v" and len(lines) == 1 + 4 * 21
    s = f.summary()
    assert s["steps"] == 3 and s["followers_at_start"] == 3 and s["followers_at_end"] == 3
    for bad in (dict(roll=math.radians(31)), dict(airspeed=11.0), dict(roll=math.nan)):
        with pytest.raises(ConfigError):
            f.set_command(**bad)


def test_the_policy_flies_each_follower_from_its_own_view():
    """A shipped policy in the live loop keeps a squad of 6 together behind a turning operator."""
    f = LiveFlight("semp", GcsConfig(followers=6), seed=3)
    f.set_command(roll=math.radians(15))
    for _ in range(60):
        f.step()
    s = f.summary()
    assert s["mean_rho"] < 120.0 and s["collisions"] == 0, s  # rule: ~65 m; the policy ~70-80 m


def _client(flight: LiveFlight, **headers) -> TestClient:
    """A TestClient that passes the station's checks: its own Origin and the token (a header set to
    None is left out)."""
    given = {"origin": ORIGIN, "authorization": f"token {TOKEN}", **headers}
    return TestClient(create_app(flight, access=ACCESS), headers={k: v for k, v in given.items() if v is not None})


@pytest.fixture()
def station():
    flight = _flight(time_factor=10.0, max_followers=6, message_burst=30)
    with _client(flight) as client:
        yield client, flight


def test_hello_commands_join_leave_and_downloads(station):
    client, flight = station
    with client.websocket_connect("/ws") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["holder"] == hello["client"] and hello["roll_bound_deg"] == 30
        ws.send_json({"type": "setpoint", "roll_deg": -12.5, "airspeed": 16})
        m = _state(ws, lambda m: m["command"] == [-12.5, 16.0])
        assert flight.command[0].item() == pytest.approx(math.radians(-12.5))
        ws.send_json({"type": "level"})
        _state(ws, lambda m: m["command"][0] == 0.0)
        ws.send_json({"type": "join"})
        m = _state(ws, lambda m: len(m["followers"]) == 4)
        assert [r[0] for r in m["followers"]] == [0, 1, 2, 3] and len(m["rho"]) == 4
        ws.send_json({"type": "leave", "id": 1})
        m = _state(ws, lambda m: len(m["followers"]) == 3)
        assert [r[0] for r in m["followers"]] == [0, 2, 3]
        ws.send_json({"type": "controller", "name": "semp"})
        _state(ws, lambda m: m["controller"] == "semp")
        ws.send_json({"type": "reset"})
        m = _state(ws, lambda m: m["step"] <= 1)
        assert len(m["followers"]) == 3
    csv = client.get("/trajectory.csv")
    assert csv.status_code == 200 and csv.text.startswith("step,uav,role,active,x,y,psi,phi,v")
    summary = client.get("/summary.json").json()
    assert summary["controller"] == "semp (shipped)" and summary["followers_at_start"] == 3
    assert client.get("/").status_code == 200 and "uPlot" in client.get("/").text


def test_pause_and_time_factor(station):
    client, flight = station
    with client.websocket_connect("/ws") as ws:
        ws.receive_json()
        ws.send_json({"type": "pause", "paused": True})
        m = _state(ws, lambda m: m["paused"])
        t0 = flight.t
        time.sleep(0.6)
        assert flight.t == t0  # nothing flies while paused
        held = _state(ws)
        assert held["step"] == m["step"] and held["t"] == m["t"]
        ws.send_json({"type": "pause", "paused": False})
        _state(ws, lambda m: not m["paused"])
        t0 = flight.t
        time.sleep(1.0)
        assert flight.t - t0 >= 4  # 10x: a decision step every 0.1 s
        ws.send_json({"type": "time_factor", "value": 1})
        m = _state(ws, lambda m: m["time_factor"] == 1.0)
        assert m["budget"]["budget_ms"] == 1000.0
        t0 = flight.t
        time.sleep(1.0)
        assert flight.t - t0 <= 2


BAD = [
    ("{not json", "malformed JSON"),
    ("[1, 2]", "JSON object"),
    ('{"roll_deg": 5}', "'type' field"),
    ('{"type": "barrel_roll"}', "unknown message type barrel_roll"),
    ('{"type": "setpoint", "roll_deg": NaN}', "setpoint.roll_deg must be in [-30, 30] deg"),
    ('{"type": "setpoint", "roll_deg": 1e999}', "setpoint.roll_deg must be in [-30, 30] deg"),
    ('{"type": "setpoint", "roll_deg": 45}', "setpoint.roll_deg must be in [-30, 30] deg"),
    ('{"type": "setpoint", "airspeed": 30}', "setpoint.airspeed must be in [12, 18] m/s"),
    ('{"type": "setpoint", "airspeed": "fast"}', "setpoint.airspeed must be in [12, 18] m/s"),
    ('{"type": "setpoint"}', "give roll_deg, airspeed or both"),
    ('{"type": "leave", "id": 6}', "leave.id must be in 0..5"),
    ('{"type": "leave", "id": 5}', "no follower 5"),  # in range, but not in the squad
    ('{"type": "time_factor", "value": 3}', "time_factor.value must be one of 1, 2, 5, 10"),
    ('{"type": "controller", "name": "gpt"}', "controller.name must be one of"),
    ('{"type": "pause", "paused": "yes"}', "pause.paused must be true or false"),
    ('{"type": "join", "count": 3}', "join.count: unknown field"),
    ('{"type": "setpoint", "roll_deg": ' + "1" * 2000 + "}", "at most 1024"),
]


def test_every_bad_message_gets_an_error_and_the_station_keeps_flying(station):
    client, _ = station
    with client.websocket_connect("/ws") as ws:
        ws.receive_json()
        for text, needle in BAD:
            ws.send_text(text)
            m = _state(ws, lambda m: False)
            assert m["type"] == "error" and needle in m["message"], (text, m)
            assert "\n" not in m["message"]
        ws.send_bytes(b"\x00\x01")
        assert "binary frames" in _state(ws, lambda m: False)["message"]
        for _ in range(3):  # fill the squad to 6, then one more
            ws.send_json({"type": "join"})
        ws.send_json({"type": "join"})
        assert "at most 6 followers" in _state(ws, lambda m: False)["message"]
        before = _state(ws)["step"]
        ws.send_json({"type": "setpoint", "roll_deg": 10})
        m = _state(ws, lambda m: m["command"][0] == 10.0 and m["step"] > before)
        assert m["type"] == "state" and len(m["followers"]) == 6
    with client.websocket_connect("/ws") as ws:  # a new page is served as before
        assert ws.receive_json()["type"] == "hello" and _state(ws)["type"] == "state"


def test_a_flood_closes_that_page_only(station):
    client, _ = station
    with client.websocket_connect("/ws") as ws:
        ws.receive_json()
        for _ in range(60):  # burst 30, 20/s sustained
            ws.send_json({"type": "level"})
        with pytest.raises(WebSocketDisconnect) as e:
            for _ in range(500):
                ws.receive_json()
        assert e.value.code == 1008
    time.sleep(0.5)  # the address's budget refills
    with client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_json({"type": "level"})
        assert _state(ws)["type"] == "state"


def test_reconnecting_does_not_reset_the_rate_limit(station):
    """25 pages in a row, each sending 20 messages (under its own burst of 30): the address's limit
    (30 at once, 20/s) holds across them."""
    client, _ = station
    st = client.app.state.station
    t0, sent, refused = time.monotonic(), 0, 0
    for _ in range(25):
        try:
            with client.websocket_connect("/ws") as ws:
                ws.receive_json()
                for _ in range(20):
                    ws.send_json({"type": "heartbeat"})
                sent += 20
        except WebSocketDisconnect as e:  # the handshake itself was refused
            assert e.code == 1008
            refused += 1
    time.sleep(0.2)
    accepted = sent - (st.rate_limited - refused)
    budget = 30 + 20 * (time.monotonic() - t0)  # the burst and the sustained rate
    assert st.rate_limited > 0 and accepted <= budget, (accepted, budget, refused)


def test_one_page_holds_the_stick_and_every_handover_is_announced(station):
    client, _ = station
    with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
        ha, hb = a.receive_json(), b.receive_json()
        assert hb["holder"] == ha["client"] == ha["holder"] != hb["client"]
        b.send_json({"type": "setpoint", "roll_deg": 20})
        assert "watching" in _state(b, lambda m: False)["message"]
        b.send_json({"type": "take_control"})  # not while a holds it
        assert "must release it" in _state(b, lambda m: False)["message"]
        assert _state(a)["holder"] == ha["client"]
        b.send_json({"type": "take_control", "force": True})
        stick = _message(a, "stick")  # the holder sees it
        assert stick["holder"] == hb["client"] and stick["previous"] == ha["client"] and "forced" in stick["reason"]
        b.send_json({"type": "setpoint", "roll_deg": 20})
        _state(a, lambda m: m["command"][0] == 20.0 and m["holder"] == hb["client"])  # every page sees it
        a.send_json({"type": "join"})
        assert "watching" in _state(a, lambda m: False)["message"]
        b.send_json({"type": "release"})
        assert _message(a, "stick")["holder"] is None
        a.send_json({"type": "take_control"})  # nobody holds it: no force needed
        assert "took the stick" in _message(b, "stick", lambda m: m["holder"] == ha["client"])["reason"]


def test_when_the_holder_drops_nobody_holds_the_stick_and_the_leader_levels():
    flight = _flight(time_factor=10.0, stick_timeout=0.5)
    with _client(flight) as client, client.websocket_connect("/ws") as watcher:
        hw = watcher.receive_json()
        assert hw["holder"] == hw["client"]  # the first page holds it
        with client.websocket_connect("/ws") as pilot:
            hp = pilot.receive_json()
            watcher.send_json({"type": "release"})
            pilot.send_json({"type": "take_control"})
            _state(watcher, lambda m: m["holder"] == hp["client"])
            pilot.send_json({"type": "setpoint", "roll_deg": -30, "airspeed": 18})
            _state(watcher, lambda m: m["command"] == [-30.0, 18.0])
        stick = _message(watcher, "stick")  # it never passes silently to another page
        assert stick["holder"] is None and stick["previous"] == hp["client"] and "went away" in stick["reason"]
        m = _state(watcher, lambda m: m["failsafe"] is not None)
        assert "nobody holds the stick" in m["failsafe"] and m["holder"] is None
        _state(watcher, lambda m: m["command"] == [0.0, 15.0])  # wings level, mid airspeed
        assert float(flight.command[0]) == 0.0 and float(flight.command[1]) == 15.0


def test_a_silent_holder_gets_the_failsafe_and_can_be_replaced():
    flight = _flight(time_factor=10.0, stick_timeout=0.5)
    with _client(flight) as client, client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
        a.receive_json(), b.receive_json()
        a.send_json({"type": "setpoint", "roll_deg": 25})
        _state(b, lambda m: m["command"][0] == 25.0)
        m = _state(b, lambda m: m["failsafe"] is not None)  # a sends nothing more (a half-open link)
        assert "silent" in m["failsafe"]
        _state(b, lambda m: m["command"][0] == 0.0)
        b.send_json({"type": "take_control"})  # a silent holder needs no force
        assert "silent" in _message(a, "stick", lambda m: m["holder"] == 1)["reason"]


def test_idle_pages_never_lock_the_holder_or_a_new_page_out(station):
    client, _ = station
    cfg = client.app.state.station.cfg
    with client.websocket_connect("/ws") as holder:
        hello = holder.receive_json()
        assert hello["holder"] == hello["client"]
        idle = [client.websocket_connect("/ws").__enter__() for _ in range(cfg.max_clients - 1)]
        for ws in idle:
            ws.receive_json()
        with client.websocket_connect("/ws") as late:  # one page past the limit: the idlest watcher goes
            assert late.receive_json()["type"] == "hello"
            with pytest.raises(WebSocketDisconnect) as e:
                for _ in range(500):
                    idle[0].receive_json()
            assert e.value.code == 1013
            holder.send_json({"type": "level"})  # the holder keeps the stick
            assert _state(holder)["holder"] == hello["client"]
        for ws in idle:
            ws.__exit__(None, None, None)


@pytest.mark.parametrize("origin", ["http://evil.example", "null", None, "http://127.0.0.1:1", "https://testserver"])
def test_a_websocket_from_another_origin_is_refused_at_the_handshake(origin, caplog):
    with _client(_flight(), origin=origin) as client:
        with pytest.raises(WebSocketDisconnect) as e, client.websocket_connect("/ws"):
            pass
        assert e.value.code == 1008
        assert client.app.state.station.clients == [] and "Origin" in caplog.text


ROUTES = ["/", "/trajectory.csv", "/summary.json", "/static/gcs.js", "/?token=" + TOKEN]


def test_a_foreign_host_is_misdirected_on_every_route():
    with _client(_flight(), host="rebound.evil.example") as client:
        for route in ROUTES:
            r = client.get(route, follow_redirects=False)
            assert r.status_code == 421, route
        with pytest.raises(WebSocketDisconnect), client.websocket_connect("/ws"):
            pass


def test_every_route_needs_the_token():
    for token, code in ((None, 401), ("w" * 43, 403)):
        auth = None if token is None else f"token {token}"
        with _client(_flight(), authorization=auth) as client:
            for route in ROUTES[1:4]:
                assert client.get(route).status_code == code, (route, token)
            page = client.get("/")
            assert page.status_code == code and "uPlot" not in page.text
            with pytest.raises(WebSocketDisconnect) as e, client.websocket_connect("/ws"):
                pass
            assert e.value.code == 1008
            assert client.get("/?token=" + "x" * 43).status_code == 403
    with _client(_flight(), authorization=None) as client:
        assert "open the URL" in client.get("/").text  # the landing page
        r = client.get("/?token=" + TOKEN, follow_redirects=False)  # the printed URL
        assert r.status_code == 303 and r.headers["location"] == "/"
        cookie = r.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie and TOKEN.lower() in cookie
        page = client.get("/")  # the cookie from now on
        assert page.status_code == 200 and "uPlot" in page.text
        assert client.get("/summary.json").status_code == 200
        with client.websocket_connect("/ws") as ws:
            assert ws.receive_json()["type"] == "hello"


def test_security_headers_on_every_response():
    with _client(_flight()) as client:
        for route in ("/", "/static/gcs.js", "/trajectory.csv", "/summary.json", "/nope"):
            h = client.get(route).headers
            assert "default-src 'self'" in h["content-security-policy"], route
            assert "frame-ancestors 'none'" in h["content-security-policy"]
            assert h["x-content-type-options"] == "nosniff" and h["referrer-policy"] == "no-referrer"
    with _client(_flight(), authorization=None) as client:  # the landing page too
        assert "frame-ancestors 'none'" in client.get("/").headers["content-security-policy"]


def test_a_thousand_summaries_during_a_10x_flight_all_succeed(station):
    client, flight = station
    t0 = flight.t
    codes = [client.get("/summary.json").status_code for _ in range(1000)]
    assert codes.count(200) == 1000 and flight.t > t0 + 5


def test_gcs_cli_rejects_bad_input(capsys):
    for args, needle in [
        (["--followers", "25"], "GcsConfig.followers"),
        (["--backend", "xplane"], "GcsConfig.backend"),
        (["--time-factor", "3"], "GcsConfig.time_factor"),
        (["--turbulence", "storm"], "HighFiConfig.turbulence"),
        (["--port", "0"], "--port must be in 1..65535"),
        (["--host", "no.such.host.invalid"], "--host"),
        (["--checkpoint", "nope.safetensors"], "nope"),
        (["--delay", "-1"], "LinkConfig.delay"),
        (["--loss", "1.5"], "LinkConfig.loss"),
        (["--token", "short"], "--token must be 16 to 256 characters"),
        (["--token", "a" * 20, "--no-token"], "give one of them"),
        (["--stick-timeout", "0"], "GcsConfig.stick_timeout"),
        (["--allow-origin", "evil.example"], "--allow-origin must be scheme://host"),
        (["--record", "tests"], "is not an empty folder"),
    ]:
        assert main(["gcs", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, (args, err)


@pytest.fixture()
def served(monkeypatch):
    """``fwflock gcs`` up to the point where it would serve: the uvicorn configs it would run."""
    import uvicorn

    configs = []
    monkeypatch.setattr(uvicorn.Server, "run", lambda self: configs.append(self.config))
    monkeypatch.delenv("FWFLOCK_GCS_TOKEN", raising=False)
    yield configs
    torch.set_num_threads(2)


def test_gcs_cli_serves_loopback_with_a_token_and_records(served, capsys, tmp_path, monkeypatch):
    assert main(["gcs", "--checkpoint", "rule", "--port", "8791", "--record", str(tmp_path / "rec")]) == 0
    out = capsys.readouterr().out
    assert served[-1].host == "127.0.0.1" and "warning" not in out
    url = next(w for w in out.split() if w.startswith("http://"))
    assert url.startswith("http://127.0.0.1:8791/?token=") and len(url.split("token=")[1]) == 43
    assert (tmp_path / "rec/flight-001/trajectory.csv").read_text().startswith("step,uav,role")
    monkeypatch.setenv("FWFLOCK_GCS_TOKEN", "from-the-environment-0123")
    assert main(["gcs", "--checkpoint", "rule", "--port", "8791", "--no-record"]) == 0
    assert "?token=from-the-environment-0123" in capsys.readouterr().out
    assert (
        main(["gcs", "--checkpoint", "rule", "--port", "8791", "--token", "given-on-the-line-0123", "--no-record"]) == 0
    )
    assert "?token=given-on-the-line-0123" in capsys.readouterr().out
    monkeypatch.delenv("FWFLOCK_GCS_TOKEN")
    assert main(["gcs", "--checkpoint", "rule", "--port", "8791", "--no-token", "--no-record"]) == 0
    assert "warning: --no-token" in capsys.readouterr().out


def test_gcs_cli_off_loopback_needs_a_token_and_tls_or_insecure(served, capsys, tmp_path):
    base = ["gcs", "--checkpoint", "rule", "--host", "0.0.0.0", "--port", "8791", "--no-record"]
    for extra, needle in [
        ([], "--certfile/--keyfile for TLS, or --insecure"),
        (["--insecure", "--no-token"], "--no-token is allowed only on a loopback --host"),
        (["--certfile", str(tmp_path / "none.pem")], "--certfile"),
    ]:
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, (extra, err)
    assert not served
    assert main([*base, "--insecure"]) == 0
    assert served[-1].host == "0.0.0.0" and "clear text" in capsys.readouterr().out


def test_json_frames_are_plain_json(station):
    client, _ = station
    with client.websocket_connect("/ws") as ws:
        ws.receive_json()
        doc = {"type": None}
        while doc["type"] != "state":
            doc = json.loads(ws.receive_text(), parse_constant=lambda c: pytest.fail(f"{c} in a frame"))
        assert (doc["type"] == "state" and doc["min_distance"] is None) or isinstance(doc["min_distance"], float)


def test_the_jsbsim_backend_flies_joins_and_leaves():
    pytest.importorskip("jsbsim", reason="needs JSBSim: pip install 'fwflock[highfi]'")
    f = LiveFlight("rule", GcsConfig(followers=2, backend="jsbsim"), seed=0)
    f.set_command(roll=math.radians(15), airspeed=16.0)
    for _ in range(3):
        f.step()
    f.join()
    f.step()
    f.leave(0)
    f.step()
    pos = f.positions()
    assert f.ids() == [1, 2] and f.squad.uavs[1] is None and f.squad.uavs[3] is not None
    assert 0.05 < pos[0, 3] < math.radians(20) and 14.5 < pos[0, 4] < 17.0  # the X8 banks and speeds up
    s = f.summary()
    assert s["backend"] == "jsbsim" and s["steps"] == 5 and s["highfi"]["turbulence"] == "none"


def test_the_station_can_fly_behind_the_shield():
    from fwflock.config import ShieldConfig

    f = LiveFlight("rule", GcsConfig(followers=4), seed=0, shield=ShieldConfig(margin=100.0, horizon=1.0))  # always on
    f.step()
    assert f.shielded == f.ids() and f.summary()["shield_rate"] == 1.0
    pytest.importorskip("jsbsim", reason="needs JSBSim: pip install 'fwflock[highfi]'")
    jsbsim = GcsConfig(followers=4, backend="jsbsim")
    f = LiveFlight("rule", jsbsim, seed=0, shield=ShieldConfig(margin=100.0, horizon=1.0))
    f.step()  # in JSBSim the shield's ground tracks take each X8's drift
    assert f.shielded == f.ids() and f.squad.drift().shape == (f.squad.state.shape[0], 2)


def test_the_station_flies_through_imperfect_links(monkeypatch):
    """Each follower observes what the links delivered: here the others' and the leader's states of
    the step before (delay 1, no dead reckoning), its own exactly; a joiner introduces itself."""
    import fwflock.gcs.live as live
    from fwflock.config import LinkConfig
    from fwflock.mdp.observation import observe_received

    seen = []
    real = live.decide_each
    monkeypatch.setattr(live, "decide_each", lambda actor, obs, high: (seen.append(obs), real(actor, obs, high))[1])
    f = LiveFlight("rule", GcsConfig(followers=3), seed=0, links=LinkConfig(delay=1, dead_reckoning=False))
    shown = f.command.clone()
    truth = [f.squad.states()]
    for _ in range(3):
        f.step()
        truth.append(f.squad.states())
    prev, now, act = truth[-2], truth[-1], f.active[None]
    n = act.shape[1]
    f.step()
    want = observe_received(
        now[None, 1:], prev[None, 0].expand(1, n, -1)[None][0], shown[None, None].expand(1, n, 2),
        prev[None, None, 1:].expand(1, n, n, -1), act,
    )  # fmt: skip
    got = seen[-1]
    assert torch.allclose(got.s_e, want.s_e, atol=1e-5) and torch.allclose(got.s_o, want.s_o, atol=1e-5)
    assert not torch.allclose(got.s_o, live.observe(now[None, 0], shown[None], now[None, 1:], act).s_o, atol=1e-3)
    slot = f.join()
    f.step()
    assert int(f.radio.age[0, slot, 1:][f.active].max()) == 0  # the joiner heard everyone at once
    assert f.summary()["links"]["delay"] == 1
    g = LiveFlight("rule", GcsConfig(followers=3), seed=0, links=LinkConfig(delay=1, intent=True))
    g.step()
    chosen = g.flown_sp.clone()  # the setpoints each follower chose at the first step
    g.step()  # their packets of that step arrive now, carrying them
    assert torch.allclose(g.radio.recv[0, 0, 2:4, 6:], chosen[2:4]) and g.summary()["links"]["intent"]


# --- a real server: sockets, threads and processes ------------------------------------------------


def _fill(flight: LiveFlight, steps: int) -> None:
    """``steps`` recorded steps at once (the same state repeated), as after a long flight."""
    with flight.lock:
        n = flight.cfg.max_followers
        flight._states = flight._states[:1] * (steps + 1)
        flight._active = flight._active[:1] * (steps + 1)
        flight._reward, flight._collided = [np.zeros(n)] * steps, [np.zeros(n, bool)] * steps
        flight._text = [csv_step(0, flight._states[0], flight._active[0])] * steps
    flight.t = steps


def _connect(server, **kw):
    from websockets.sync.client import connect

    return connect(
        server.base.replace("http", "ws") + "ws", origin=server.base.rstrip("/"),
        additional_headers={"Authorization": f"token {server.token}"}, **kw,
    )  # fmt: skip


def test_half_open_sockets_and_unfinished_requests_are_closed_within_the_handshake_timeout():
    import socket

    from fwflock.gcs.uvicorn_host import BackgroundServer

    with BackgroundServer(_flight(handshake_timeout=1.0)) as server:
        socks = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(3)]
        socks[1].sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # headers never finished
        socks[2].sendall(b"GET /ws HTTP/1.1\r\n")
        t0 = time.monotonic()
        for s in socks:
            s.settimeout(5.0)
            assert s.recv(1024) == b""  # closed by the server
            s.close()
        assert time.monotonic() - t0 < 3.0
        with _connect(server) as ws:  # and the station still serves
            assert json.loads(ws.recv())["type"] == "hello"


DOWNLOADERS = """
import json, sys, threading
import httpx2 as httpx

base, token, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
sizes = []

def download():
    with httpx.Client(headers={"Authorization": f"token {token}"}, timeout=60) as c:
        with c.stream("GET", base + "trajectory.csv") as r:
            sizes.append((r.status_code, sum(chunk.count(b"\\n") for chunk in r.iter_bytes())))

threads = [threading.Thread(target=download) for _ in range(n)]
for t in threads:
    t.start()
for t in threads:
    t.join()
print(json.dumps(sizes))
"""
"""Browsers downloading at once: a process of their own, as browsers are, so that what holds the
server's interpreter is the server's own work."""


def test_parallel_downloads_of_a_long_flight_do_not_stop_the_engine():
    """12 downloads of trajectory.csv at 36,000 recorded steps (built in threads, streamed) while the
    station flies at 10x; the gaps between frames are measured in benchmarks/gcs.py."""
    import subprocess

    from fwflock.gcs.uvicorn_host import BackgroundServer

    flight = _flight(time_factor=10.0)
    _fill(flight, 36_000)
    with BackgroundServer(flight) as server:
        time.sleep(0.3)
        t0, w0 = flight.t, time.monotonic()
        run = subprocess.run(
            [sys.executable, "-c", DOWNLOADERS, server.base, server.token, "12"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        wall, steps = time.monotonic() - w0, flight.t - t0
    assert run.returncode == 0, run.stderr
    rows = 1 + (1 + flight.cfg.max_followers) * 36_001
    assert [tuple(x) for x in json.loads(run.stdout)] == [(200, rows)] * 12
    assert steps >= 1 and steps >= 2 * wall, (steps, wall)  # 10 steps/s when nothing is in the way


def test_resets_cost_the_other_pages_no_frames():
    """The holder resets 19 times a second (under the rate limit) while a watcher counts its frames."""
    import threading

    from fwflock.gcs.uvicorn_host import BackgroundServer

    with BackgroundServer(_flight(time_factor=10.0)) as server:
        stop = threading.Event()
        with _connect(server, max_queue=None) as pilot, _connect(server) as watcher:  # the pilot never reads
            assert json.loads(pilot.recv())["holder"] == 0

            def storm():
                while not stop.wait(1 / 19):
                    pilot.send(json.dumps({"type": "reset"}))

            thread = threading.Thread(target=storm)
            thread.start()
            frames, t0 = 0, time.monotonic()
            while time.monotonic() - t0 < 2.0:
                frames += json.loads(watcher.recv(timeout=2.0))["type"] == "state"
            stop.set()
            thread.join()
    assert frames / 2.0 >= 0.5 * server.flight.cfg.display_hz, frames  # 20/s asked


def test_a_killed_station_leaves_a_readable_recording(tmp_path):
    import csv
    import os
    import signal
    import subprocess
    import sys

    from fwflock.gcs.uvicorn_host import free_port

    rec = tmp_path / "rec"
    cmd = [sys.executable, "-m", "fwflock.cli", "gcs", "--checkpoint", "rule", "--followers", "3",
           "--time-factor", "10", "--port", str(free_port()), "--record", str(rec)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    path = rec / "flight-001" / "trajectory.csv"
    try:
        t0 = time.monotonic()
        while not (path.exists() and path.read_text().count("\n") > 1 + 21 * 20):  # 20 steps flown
            assert proc.poll() is None and time.monotonic() - t0 < 60, "the station did not fly"
            time.sleep(0.2)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["step", "uav", "role", "active", "x", "y", "psi", "phi", "v"]
    assert all(len(r) == 9 for r in rows[1:]) and (len(rows) - 1) % 21 == 0  # whole steps only
    steps = [int(r[0]) for r in rows[1::21]]
    assert steps == list(range(len(steps))) and len(steps) >= 20
