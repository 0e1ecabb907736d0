"""The whole MAVLink loop on loopback: ``fwflock sitl`` flies JSBSim X8s that speak MAVLink, and
``fwflock follow`` flies its followers through GUIDED, each in its own process."""

import csv
import json
import subprocess
import sys
import time

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("jsbsim")

from test_mavlink_sitl import free_port


@pytest.mark.slow  # about a minute: 5 followers, 60 simulated seconds at 4x
def test_sitl_and_follow_fly_five_followers_through_guided(tmp_path):
    """Both ends run, no two followers come within 2 m, every follower is commanded in GUIDED, and the
    logs are written (the parity with the direct transfer is measured in benchmarks/mavlink_loop.py)."""
    base = free_port(span=12)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "fwflock.cli", "sitl", "--followers", "5", "--duration", "60", "--speedup", "4",
         "--seed", "100", "--base-port", str(base), "--out", str(tmp_path / "sitl")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    swarm = tmp_path / "sitl" / "swarm.toml"
    for _ in range(200):  # written before the flight starts
        if swarm.exists() or sitl.poll() is not None:
            break
        time.sleep(0.1)
    follow = subprocess.run(
        [sys.executable, "-m", "fwflock.cli", "follow", "--swarm", str(swarm), "--checkpoint", "semp",
         "--end-timeout", "5", "--out", str(tmp_path / "follow")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    _, err = sitl.communicate(timeout=300)
    assert sitl.returncode == 0, err
    assert follow.returncode == 0, follow.stderr
    summary = json.loads((tmp_path / "sitl" / "summary.json").read_text())
    assert summary["min_follower_distance"] > 2.0, summary["min_follower_distance"]
    assert summary["score"]["steps"] == 60 and summary["score"]["collisions"] == 0
    assert "latency from the leader" in follow.stdout
    with open(tmp_path / "follow" / "decisions.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    commanded = {r["sysid"] for r in rows if r["commanded"] in ("1", "True", "true")}
    assert commanded == {"2", "3", "4", "5", "6"}
    assert all(r["mode"] in ("15", "GUIDED") for r in rows if r["commanded"] in ("1", "True", "true"))
    assert (tmp_path / "follow" / "follow.tlog").stat().st_size > 10_000
    assert (tmp_path / "follow" / "trajectory.csv").stat().st_size > 1_000


@pytest.mark.slow  # about 40 s: 3 followers, 40 simulated seconds at 4x
@pytest.mark.parametrize("link", ["own", "hub"])
def test_one_companion_process_per_follower(tmp_path, link):
    """Decentralized as in the paper: one ``fwflock follow`` per follower, each reading the leader and
    the other followers; either on every vehicle's own endpoint (``own``, several clients each) or
    all on the one link of ``sitl --hub``, told apart by system id (``hub``)."""
    n = 3
    base = free_port(span=2 * (n + 1) + 1)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "fwflock.cli", "sitl", "--followers", str(n), "--duration", "40", "--speedup", "4",
         "--seed", "101", "--base-port", str(base), *(["--hub"] if link == "hub" else []),
         "--out", str(tmp_path / "sitl")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    vehicles = tmp_path / "sitl" / "vehicles.json"
    for _ in range(200):  # written before the flight starts
        if vehicles.exists() or sitl.poll() is not None:
            break
        time.sleep(0.1)
    rows = json.loads(vehicles.read_text())["vehicles"]
    conn = {r["sysid"]: (f"{r['sysid']}@{r['endpoints']['hub']}" if link == "hub" else r["endpoints"]["companion"])
            for r in rows}  # fmt: skip
    companions = []
    for s in range(2, n + 2):
        peers = [a for p in range(2, n + 2) if p != s for a in ("--peer", conn[p])]
        companions.append(subprocess.Popen(
            [sys.executable, "-m", "fwflock.cli", "follow", "--self", conn[s], "--leader", conn[1], *peers,
             "--checkpoint", "semp", "--end-timeout", "5", "--out", str(tmp_path / f"follow{s}")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        ))  # fmt: skip
    for c in companions:
        _, err = c.communicate(timeout=300)
        assert c.returncode == 0, err
    _, err = sitl.communicate(timeout=300)
    assert sitl.returncode == 0, err
    summary = json.loads((tmp_path / "sitl" / "summary.json").read_text())
    assert summary["min_follower_distance"] > 2.0 and summary["score"]["collisions"] == 0, summary
    for s in range(2, n + 2):
        with open(tmp_path / f"follow{s}" / "decisions.csv", newline="") as fh:
            decided = list(csv.DictReader(fh))
        flown = [r for r in decided if r["commanded"] == "1"]
        assert {r["sysid"] for r in decided} == {str(s)} and len(flown) >= 30, (s, len(flown))
