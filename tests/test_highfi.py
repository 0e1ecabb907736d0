"""The JSBSim transfer test: the X8 trims, its autopilot responds within bounds, flights run."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from fwflock.cli import main
from fwflock.config import ConfigError, HighFiConfig
from fwflock.highfi.checks import step_responses, trim_table, turn_rates
from fwflock.highfi.run import run_batch, run_flight
from fwflock.highfi.uav import X8, LocalFrame


def test_x8_trims_in_level_flight_at_12_15_18():
    for row in trim_table((12.0, 15.0, 18.0)):
        assert row["trimmed"], row
        assert 0.0 < row["throttle"] < 1.0 and -5.0 < row["alpha_deg"] < 12.0, row
    # Trimmed flight stays put for 30 s with the autopilot holding the trim point.
    u = X8(LocalFrame(), 0.0, 0.0, 0.0, 15.0, 100.0)
    u.run(30.0)
    assert abs(u.altitude - 100.0) < 1.0 and abs(u.state()[4] - 15.0) < 0.2 and abs(u.state()[3]) < 0.01


def test_autopilot_step_responses_within_bounds():
    r = step_responses()
    assert r["roll"]["overshoot_pct"] < 10 and r["roll"]["settling_time_s"] < 3.0
    for k in ("airspeed up", "airspeed down"):
        assert r[k]["overshoot_pct"] < 10 and r[k]["settling_time_s"] < 8.0, (k, r[k])
    assert r["altitude"]["overshoot_pct"] < 10 and r["altitude"]["settling_time_s"] < 20.0
    for k, v in r.items():
        assert abs(v["final_error"]) < 0.05 * abs(v["to"] - v["from"]), (k, v["final_error"])


def test_turn_rate_is_close_to_eq1():
    for row in turn_rates((20.0,), (15.0,)):
        assert abs(row["bank_deg"] - 20.0) < 0.5
        assert row["jsbsim_rate_deg_s"] < 0  # right bank: psi decreases in fwflock's frame, as in eq. (1)
        assert -15.0 < row["gap_pct"] < 0.0  # no rudder: a steady sideslip makes the turn a little slower


def test_frame_round_trip():
    frame = LocalFrame()
    lat, lon = frame.to_latlon(123.0, -456.0)
    x, y = frame.to_xy(math.radians(lat), math.radians(lon))
    assert x == pytest.approx(123.0, abs=1e-6) and y == pytest.approx(-456.0, abs=1e-6)


def test_short_flight_keeps_rho_bounded(tmp_path):
    cfg = HighFiConfig(followers=2, duration=30.0)
    s = run_flight("rule", tmp_path / "rule", cfg, seed=1)
    assert s["steps"] == 30 and s["collisions"] == 0
    rows = list(csv_rows(tmp_path / "rule" / "trajectory.csv"))
    assert len(rows) == 31 * 3 and rows[0]["role"] == "leader"
    rho = rho_series(rows)
    assert rho.max() < 200.0 and rho[-1].mean() < rho[0].mean()  # closing in on the leader
    assert s["altitude_min"] > 95.0 and s["altitude_max"] < 105.0
    # The shipped policy, unchanged, flies the same scenario to the end with finite states.
    p = run_flight("semp", tmp_path / "semp", cfg, seed=1)
    # From 100-150 m out it closes in: mean rho 75 m and a reward of -15 (the rule controller: 79 m, -16).
    assert p["steps"] == 30 and p["mean_rho"] < 100.0 and p["reward"] > -40.0 and p["collisions"] == 0
    assert (tmp_path / "semp" / "highfi.png").stat().st_size > 10_000


def csv_rows(path):
    import csv

    with open(path, newline="") as fh:
        yield from csv.DictReader(fh)


def rho_series(rows):
    steps = sorted({int(r["step"]) for r in rows})
    out = []
    for t in steps:
        rs = [r for r in rows if int(r["step"]) == t]
        lead = next(r for r in rs if r["role"] == "leader")
        out.append(
            [
                math.hypot(float(r["x"]) - float(lead["x"]), float(r["y"]) - float(lead["y"]))
                for r in rs
                if r["role"] == "follower"
            ]
        )
    return np.array(out)


def test_onnx_followers_fly_like_pytorch(tmp_path):
    pytest.importorskip("onnxruntime")
    cfg = HighFiConfig(followers=2, duration=8.0)
    run_flight("semp", tmp_path / "pt", cfg, seed=2)
    b = run_flight("semp", tmp_path / "onnx", cfg, seed=2, onnx=True)
    assert b["runtime"] == "onnxruntime" and (tmp_path / "onnx" / "actor.onnx").exists()
    ra = rho_series(list(csv_rows(tmp_path / "pt" / "trajectory.csv")))
    rb = rho_series(list(csv_rows(tmp_path / "onnx" / "trajectory.csv")))
    np.testing.assert_allclose(ra, rb, atol=0.05)


def _fly_x8(seconds=5.0, **kw):
    u = X8(LocalFrame(), 0.0, 0.0, 0.0, 15.0, 100.0, **kw)
    u.run(seconds)
    return u


def test_wind_drifts_the_track_and_turbulence_is_seeded():
    calm = _fly_x8(10.0)
    windy = _fly_x8(10.0, wind_speed=6.0, wind_from=270.0)  # from the west: the air moves east, -y here
    assert windy.fdm["atmosphere/wind-east-fps"] > 0 and windy.state()[1] < calm.state()[1] - 5.0
    turb = [_fly_x8(turbulence="moderate", seed=s).fdm["atmosphere/turb-north-fps"] for s in (0, 0, 1)]
    assert turb[0] == turb[1] and turb[0] != turb[2] and turb[0] != 0.0
    assert calm.fdm["atmosphere/turb-north-fps"] == 0.0


def test_an_x8_reports_the_wind_it_flies_in_as_its_drift():
    """Ground velocity less true airspeed along the heading: the steady wind once the X8 has settled,
    wherever it heads (a wind from the west blows east, -y in fwflock's frame); no wind, no drift."""
    for psi in (0.0, 2.0):
        u = X8(LocalFrame(), 0.0, 0.0, psi, 15.0, 100.0, wind_speed=8.0, wind_from=270.0, wind_ramp=5.0)
        u.run(20.0)
        dx, dy = u.drift()
        assert dx == pytest.approx(0.0, abs=0.05) and dy == pytest.approx(-8.0, abs=0.05), (psi, dx, dy)
    assert max(map(abs, _fly_x8(10.0).drift())) < 0.01


def test_batch_reports_spread_over_seeds_and_winds(tmp_path):
    md = run_batch("rule", tmp_path / "batch", HighFiConfig(followers=2, duration=8.0), [0, 1], [0.0, 5.0], log=print)
    doc = json.loads((tmp_path / "batch" / "batch.json").read_text())
    assert [r["wind_speed"] for r in doc["rows"]] == [0.0, 5.0] and len(doc["flights"]) == 4
    by_wind = [[f["mean_rho"] for f in doc["flights"] if f["highfi"]["wind_speed"] == w] for w in (0.0, 5.0)]
    assert by_wind[0] != by_wind[1]  # the wind changes the flights
    for row, flights in zip(doc["rows"], by_wind):  # each row recomputed from its per-flight summaries
        assert row["flights"] == len(flights) == 2
        assert row["mean_rho_mean"] == pytest.approx(np.mean(flights), rel=1e-12)
        assert row["mean_rho_sd"] == pytest.approx(np.std(flights, ddof=1), rel=1e-9)
        assert row["mean_rho_min"] == min(flights) and row["mean_rho_max"] == max(flights)
        rewards = [f["reward"] for f in doc["flights"] if f["highfi"]["wind_speed"] == row["wind_speed"]]
        assert row["reward_mean"] == pytest.approx(np.mean(rewards), rel=1e-12)
    assert "| 5 | 2 |" in md.read_text()


def test_highfi_config_and_cli_errors():
    with pytest.raises(ConfigError, match=r"HighFiConfig\.turbulence"):
        HighFiConfig(turbulence="hurricane")
    with pytest.raises(ConfigError, match=r"HighFiConfig\.wind_speed"):
        HighFiConfig(wind_speed=40.0)
    assert main(["highfi", "--checkpoint", "rule", "--followers", "0"]) == 2
    assert main(["highfi", "--checkpoint", "/nonexistent"]) == 2


def test_response_fits_recover_known_parameters():
    from fwflock.highfi.fit import first_order, fit_second_order, fit_tau, format_fit, second_order

    t = np.linspace(0, 10, 201)
    noise = np.random.default_rng(0).normal(0, 1e-3, t.shape)
    steps = [(t, 15 + 3 * first_order(t, 1.7) + noise, 15.0, 18.0), (t, 15 - 3 * first_order(t, 1.7), 15.0, 12.0)]
    tau, rms = fit_tau(steps)
    assert tau == pytest.approx(1.7, rel=0.01) and rms < 2e-3
    y = 0.3 * second_order(t, 4.0, 0.6)
    om, ze, rms2 = fit_second_order([(t, y, 0.0, 0.3)])
    assert om == pytest.approx(4.0, rel=0.03) and ze == pytest.approx(0.6, abs=0.03) and rms2 < 2e-3
    # The three regimes of the second-order step all start at 0 and settle at 1.
    for zeta in (0.5, 1.0, 2.0):
        r = second_order(t, 3.0, zeta)
        assert abs(r[0]) < 1e-9 and abs(r[-1] - 1) < 1e-3
    row = {"parameter": "tau", "data": "d", "current": 1.0, "current_rms": 0.5, "fitted": tau, "fitted_rms": rms}
    assert "| tau | d | 1 |" in format_fit({"rows": [{**row, "per_step": [tau], "units": "m/s"}]})


def test_highfi_cli_on_good_input(tmp_path, capsys):
    """The three JSBSim commands as a user runs them: one flight, a batch, and the checks."""
    one = tmp_path / "one"
    assert main(["highfi", "--checkpoint", "rule", "--followers", "2", "--duration", "6", "--out", str(one)]) == 0
    s = json.loads((one / "summary.json").read_text())
    assert s["steps"] == 6 and math.isfinite(s["reward"]) and (one / "highfi.png").exists()
    batch = tmp_path / "batch"
    args = ["highfi", "--checkpoint", "rule", "--batch", "--followers", "2", "--duration", "5", "--seeds", "0", "1"]
    args += ["--winds", "0", "3", "--turbulence", "none", "light", "--workers", "1", "--out", str(batch)]
    assert main(args) == 0
    doc = json.loads((batch / "batch.json").read_text())
    assert [(r["turbulence"], r["wind_speed"]) for r in doc["rows"]] == [
        ("none", 0.0), ("none", 3.0), ("light", 0.0), ("light", 3.0)
    ]  # fmt: skip
    for row in doc["rows"]:  # each row recomputed from its flights' own summaries
        fl = [
            f
            for f in doc["flights"]
            if (f["highfi"]["turbulence"], f["highfi"]["wind_speed"]) == (row["turbulence"], row["wind_speed"])
        ]
        assert len(fl) == row["flights"] == 2
        for k in ("reward", "mean_rho", "min_distance"):
            xs = np.array([f[k] for f in fl])
            assert row[f"{k}_mean"] == pytest.approx(xs.mean()) and row[f"{k}_sd"] == pytest.approx(xs.std(ddof=1))
            assert row[f"{k}_min"] == pytest.approx(xs.min()) and row[f"{k}_max"] == pytest.approx(xs.max())
    assert "All 8 flights" in (batch / "batch.md").read_text()
    assert main(["highfi", "--checkpoint", "rule", "--turbulence", "none", "light", "--out", str(one)]) == 2
    chk = tmp_path / "chk"
    assert main(["highfi-check", "--out", str(chk)]) == 0
    checks = json.loads((chk / "checks.json").read_text())
    assert {"trim", "steps", "turns"} <= set(checks) and (chk / "step_responses.png").exists()


def test_a_batch_flies_through_the_links_it_is_given(tmp_path):
    """``--batch`` with ``--delay/--loss`` flies each flight as the single-flight command does."""
    links = ["--delay", "1", "--loss", "0.5", "--followers", "2", "--duration", "6", "--seed", "3"]
    assert main(["highfi", "--checkpoint", "rule", *links, "--out", str(tmp_path / "one")]) == 0
    one = json.loads((tmp_path / "one" / "summary.json").read_text())
    args = ["highfi", "--checkpoint", "rule", "--batch", *links, "--seeds", "3", "--winds", "0", "--workers", "1"]
    assert main([*args, "--no-progress", "--out", str(tmp_path / "batch")]) == 0
    (flight,) = json.loads((tmp_path / "batch" / "batch.json").read_text())["flights"]
    assert flight["links"]["delay"] == 1 and flight["links"]["loss"] == 0.5
    assert flight["reward"] == one["reward"] and flight["min_distance"] == one["min_distance"]


def test_a_wind_ramp_spares_the_airspeed_the_step_of_a_wind_switched_on_at_once():
    """A 10 m/s wind switched on after the still-air trim steps each X8's airspeed by the wind along
    its heading (into the wind up, downwind towards a stall); risen over 10 s, the autopilot holds
    15 m/s within about a metre per second, and the wind is whole once the ramp is over."""
    f = LocalFrame()
    spread = {}
    for ramp in (0.0, 10.0):
        for psi in (0.0, math.pi):  # north into a wind from the north, and south with it
            u = X8(f, 0.0, 0.0, psi, 15.0, wind_speed=10.0, wind_from=0.0, wind_ramp=ramp)
            v = []
            for _ in range(24):
                u.run(0.5)
                v.append(u.state()[4])
            spread[ramp, psi] = (min(v), max(v))
            assert u.fdm["atmosphere/wind-north-fps"] * 0.3048 == pytest.approx(-10.0)  # blowing south
    assert spread[0.0, 0.0][1] > 21.0 and spread[0.0, math.pi][0] < 9.0
    for psi in (0.0, math.pi):
        lo, hi = spread[10.0, psi]
        assert lo > 13.8 and hi < 16.2, (psi, lo, hi)
    with pytest.raises(ConfigError, match=r"HighFiConfig\.wind_ramp"):
        HighFiConfig(wind_ramp=-1.0)
