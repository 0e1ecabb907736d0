"""The ground control station: the live flight, the WebSocket protocol and the CLI (no browser here)."""

import json
import math
import time

import numpy as np
import pytest
import torch
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from fwflock.cli import main
from fwflock.config import ConfigError, GcsConfig, ScenarioConfig
from fwflock.gcs.live import LiveFlight
from fwflock.gcs.server import create_app


def _flight(**kw) -> LiveFlight:
    return LiveFlight(kw.pop("checkpoint", "rule"), GcsConfig(**{"followers": 3, **kw}), seed=1)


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


@pytest.fixture()
def station():
    flight = _flight(time_factor=10.0, max_followers=6, message_burst=30)
    with TestClient(create_app(flight)) as client:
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
    with client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_json({"type": "level"})
        assert _state(ws)["type"] == "state"


def test_one_page_holds_the_stick_the_others_watch(station):
    client, _ = station
    with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
        ha, hb = a.receive_json(), b.receive_json()
        assert hb["holder"] == ha["client"] != hb["client"]
        b.send_json({"type": "setpoint", "roll_deg": 20})
        m = _state(b, lambda m: False)
        assert m["type"] == "error" and "watching" in m["message"]
        b.send_json({"type": "take_control"})
        _state(b, lambda m: m["holder"] == hb["client"])
        b.send_json({"type": "setpoint", "roll_deg": 20})
        _state(a, lambda m: m["command"][0] == 20.0)  # every page sees the flight the holder flies
        a.send_json({"type": "join"})
        assert "watching" in _state(a, lambda m: False)["message"]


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
    ]:
        assert main(["gcs", *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, (args, err)


def test_gcs_cli_binds_loopback_and_warns_otherwise(monkeypatch, capsys):
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append(kw))
    assert main(["gcs", "--checkpoint", "rule", "--port", "8791"]) == 0
    assert calls[-1]["host"] == "127.0.0.1" and "warning" not in capsys.readouterr().out
    assert main(["gcs", "--checkpoint", "rule", "--host", "0.0.0.0", "--port", "8791"]) == 0
    assert calls[-1]["host"] == "0.0.0.0" and "anyone who can reach this network" in capsys.readouterr().out
    torch.set_num_threads(2)


def test_json_frames_are_plain_json(station):
    client, _ = station
    with client.websocket_connect("/ws") as ws:
        ws.receive_json()
        text = ws.receive_text()
        doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in a frame"))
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
