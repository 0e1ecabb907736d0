"""``fwflock follow``: the companion against tiny scripted MAVLink vehicles (pymavlink, UDP on loopback).

Each fake vehicle listens on an ephemeral port (the companion connects with ``udpout:`` and speaks
first, as with ``fwflock sitl``), streams HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD and
NAV_CONTROLLER_OUTPUT from a scripted state with its clock running ``SPEEDUP`` times real time,
answers COMMAND_LONG with COMMAND_ACK and records what it receives.
"""

import math
import os
import socket
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
mavutil = pytest.importorskip("pymavlink.mavutil")

from fwflock.config import SimConfig  # noqa: E402
from fwflock.eval.follower import follower_actor  # noqa: E402
from fwflock.mavlink.companion import Companion, FollowConfig, specs_from_args  # noqa: E402
from fwflock.mavlink.link import ATTITUDE_MASK, GUIDED, Telemetry, VehicleSpec, drift  # noqa: E402
from fwflock.mavlink.sitl import free_ports  # noqa: E402

M = mavutil.mavlink
SPEEDUP = 5.0  # vehicle seconds per wall second: a decision every 0.2 s
LAT0, LON0 = 47.0, 8.0


class FakeVehicle:
    """A scripted vehicle: position ``north``, ``east`` [m] from (LAT0, LON0), heading north, ``mode``."""

    def __init__(self, sysid, north=0.0, east=0.0, mode=GUIDED, mav_type=M.MAV_TYPE_FIXED_WING, key=None, hub=None):
        self.riders: list[FakeVehicle] = []  # other vehicles on this one's link (a shared link, by system id)
        if hub is None:
            self.port = free_ports()
            self.conn = mavutil.mavlink_connection(
                f"udpin:127.0.0.1:{self.port}", source_system=sysid, source_component=1, dialect="ardupilotmega"
            )
            if key is not None:
                self.conn.setup_signing(key, sign_outgoing=True)
            self.mav = self.conn.mav
        else:  # on ``hub``'s link, with an encoder of its own; the hub's thread runs it
            self.port, self.conn = hub.port, hub.conn
            self.mav = type(self.conn.mav)(self.conn, srcSystem=sysid, srcComponent=1)
            hub.riders.append(self)
        self.sysid, self.north, self.east, self.mode, self.mav_type = sysid, north, east, mode, mav_type
        self.silent = False
        self.nav_roll, self.aspd_error = 0.0, 0.0  # deg; cm/s, as ArduPlane sends it
        self.drift_east = 0.0  # [m/s] of ground velocity east on top of its 15 m/s north: a crosswind
        self.heard = False
        self.corrupt = False  # every other GLOBAL_POSITION_INT with INT32_MAX latitude, ATTITUDE with NaN roll
        self.received: list = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.t0 = time.monotonic()
        self.thread = threading.Thread(target=self._loop, daemon=True) if hub is None else None
        if self.thread is not None:
            self.thread.start()

    @property
    def conn_string(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def got(self, kind: str) -> list:
        """What the companion sent of ``kind``; COMMAND_LONG without its requests of stream rates
        (SET_MESSAGE_INTERVAL, telemetry a ground station asks for too: :meth:`streams`)."""
        with self.lock:
            out = [m for m in self.received if m.get_type() == kind]
        if kind == "COMMAND_LONG":
            out = [m for m in out if m.command != M.MAV_CMD_SET_MESSAGE_INTERVAL]
        return out

    def streams(self) -> dict[int, float]:
        """Message id -> interval [us] that the companion asked for."""
        with self.lock:
            return {int(m.param1): m.param2 for m in self.received if m.get_type() == "COMMAND_LONG"
                    and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL}  # fmt: skip

    def _send_state(self, k: int) -> None:
        mav = self.mav
        boot = int((time.monotonic() - self.t0) * SPEEDUP * 1000)
        lat = LAT0 + self.north / 111_195.0
        lon = LON0 + self.east / (111_195.0 * math.cos(math.radians(LAT0)))
        bad = self.corrupt and k % 2 == 0
        mav.global_position_int_send(
            boot, 2**31 - 1 if bad else int(lat * 1e7), int(lon * 1e7), 100_000, 100_000, 1500,
            round(self.drift_east * 100), 0, 0,
        )  # fmt: skip
        mav.attitude_send(boot, math.nan if bad else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        mav.vfr_hud_send(15.0, 15.0, 0, 50, 100.0, 0.0)
        mav.nav_controller_output_send(self.nav_roll, 0.0, 0, 0, 0, 0.0, self.aspd_error, 0.0)

    def _loop(self) -> None:
        k = 0
        while not self.stop.is_set():
            on_link = [self, *self.riders]  # riders may board after the thread started
            while (msg := self.conn.recv_msg()) is not None:
                if msg.get_type() == "BAD_DATA":
                    continue
                to = getattr(msg, "target_system", 0)
                for v in on_link:
                    if to in (0, v.sysid):  # addressed to it, or to everyone
                        with v.lock:
                            v.received.append(msg)
                        if msg.get_type() == "COMMAND_LONG":
                            v.mav.command_ack_send(msg.command, M.MAV_RESULT_ACCEPTED)
                    v.heard = True
            for v in on_link:
                if not v.silent and v.heard:  # udpin: it can answer once the companion spoke
                    if k % 10 == 0:
                        v.mav.heartbeat_send(v.mav_type, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, v.mode, 4)
                    v._send_state(k)
            k += 1
            time.sleep(0.02)

    def close(self) -> None:
        if self.thread is not None:  # a rider's link closes with its hub
            self.stop.set()
            self.thread.join(2)
            self.conn.close()


@pytest.fixture
def squad():
    made = []

    def make(*args, **kwargs):
        v = FakeVehicle(*args, **kwargs)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


def start(tmp_path, leader, follower, key=None, shield=None, sysids=False, **cfg):
    """A companion flying ``follower`` behind ``leader`` with the rule controller, in a thread; with
    ``sysids``, each vehicle's system id is given beforehand, as ``--swarm`` gives it."""
    actor, sim, _, _ = follower_actor("rule")
    ids = (leader.sysid, follower.sysid) if sysids else (None, None)
    specs = [VehicleSpec(leader.conn_string, "leader", ids[0], name="leader"),
             VehicleSpec(follower.conn_string, "follower", ids[1])]  # fmt: skip
    cfg = FollowConfig(**{"leader_timeout": 0.5, "self_timeout": 0.5, "end_timeout": 1.0, **cfg})
    comp = Companion(specs, actor, sim, tmp_path / "out", shield, cfg=cfg, key=key)
    done = threading.Event()
    thread = threading.Thread(target=lambda: (comp.run(stop=done.is_set), None), daemon=True)
    thread.start()
    return comp, done, thread


def wait(cond, timeout=4.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


def roll_of(msg) -> float:
    w, x, y, z = msg.q
    return math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))


def test_commands_a_guided_follower_towards_the_leader(tmp_path, squad):
    leader = squad(1)
    leader.nav_roll, leader.aspd_error = 10.0, 200.0  # rolling to 10 deg, 2 m/s below its target
    follower = squad(2, north=-20.0, east=-150.0)  # the leader is ahead on its right
    comp, done, thread = start(tmp_path, leader, follower)
    try:
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 3 and comp.acked[M.MAV_CMD_DO_CHANGE_SPEED])
        # 1 Hz: the second one knows its system id
        assert wait(lambda: min(len(leader.got("HEARTBEAT")), len(follower.got("HEARTBEAT"))) >= 2)
    finally:
        done.set()
        thread.join(3)
    targets = follower.got("SET_ATTITUDE_TARGET")
    assert all(m.type_mask == ATTITUDE_MASK and m.target_system == 2 for m in targets)
    assert roll_of(targets[-1]) > 0  # roll right, towards the leader (MAVLink roll: right wing down > 0)
    assert follower.streams() == {
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1e5,
        M.MAVLINK_MSG_ID_ATTITUDE: 1e5,
        M.MAVLINK_MSG_ID_VFR_HUD: 1e5,
        M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 1e5,
    }  # 10 Hz, from the first HEARTBEAT on
    speeds = follower.got("COMMAND_LONG")
    assert speeds[0].command == M.MAV_CMD_DO_CHANGE_SPEED and speeds[0].param1 == 0
    sim = SimConfig()
    assert sim.v_min <= speeds[0].param2 <= sim.v_max
    # nothing that arms, takes off, lands or changes mode
    assert all(m.command == M.MAV_CMD_DO_CHANGE_SPEED for m in speeds)
    assert not follower.got("SET_MODE")
    # a companion shares its vehicle's system id, with the onboard computer's component id, on every link
    beats = follower.got("HEARTBEAT")[-1], leader.got("HEARTBEAT")[-1]
    assert [(m.get_srcSystem(), m.get_srcComponent(), m.type) for m in beats] == [
        (2, 191, M.MAV_TYPE_ONBOARD_CONTROLLER)
    ] * 2
    out = tmp_path / "out"
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "step,uav,role,active,x,y,psi,phi,v" and len(rows) >= 1 + 2 * 3
    assert rows[1].startswith("0,0,leader,1,") and any(r.split(",")[1:4] == ["1", "follower", "1"] for r in rows)
    decisions = (out / "decisions.csv").read_text().splitlines()
    assert len(decisions) >= 3 and decisions[1].split(",")[5] == "1"
    assert comp.leader_setpoint == pytest.approx((math.radians(10.0), 17.0))  # (phi_d^l, v_d^l) shown
    assert decisions[0].split(",")[-3:] == ["leader_phi_d", "leader_v_d", "latency_ms"]
    assert [float(v) for v in decisions[-1].split(",")[-3:-1]] == pytest.approx([math.radians(10.0), 17.0], rel=1e-5)
    assert 0 < float(decisions[-1].split(",")[-1]) < 10_000  # ms, from the leader's telemetry to the command
    log = mavutil.mavlink_connection(str(out / "follow.tlog"), dialect="ardupilotmega")
    kinds = set()
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
    assert {"SET_ATTITUDE_TARGET", "GLOBAL_POSITION_INT", "COMMAND_ACK", "HEARTBEAT"} <= kinds


def test_asks_for_state_streams_when_the_system_ids_are_known_beforehand(tmp_path, squad):
    """--swarm gives the system ids: the companion still asks each vehicle for its states at --stream-hz
    (it once did so only for a vehicle whose id it learnt from its HEARTBEAT, and a swarm decided on
    1 Hz states, up to a second old)."""
    leader, follower = squad(1), squad(2, north=-20.0, east=-150.0)
    _, done, thread = start(tmp_path, leader, follower, sysids=True)
    try:
        assert wait(lambda: len(leader.streams()) == 4 and len(follower.streams()) == 4)
    finally:
        done.set()
        thread.join(3)
    assert set(leader.streams().values()) == {100_000.0}  # 10 Hz


def test_the_shield_with_no_other_follower_in_view_lets_the_policy_fly(tmp_path, squad):
    """A lone follower (or one whose peers are all dropped) has nothing to keep apart from: the shield
    passes the policy's action, where it once stopped the companion."""
    from fwflock.config import ShieldConfig

    leader, follower = squad(1), squad(2, north=-20.0, east=-150.0)
    _, done, thread = start(tmp_path, leader, follower, shield=ShieldConfig())
    try:
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
    finally:
        done.set()
        thread.join(3)
    assert not thread.is_alive()
    rows = (tmp_path / "out" / "decisions.csv").read_text().splitlines()[1:]
    assert rows and all(r.split(",")[8] == "0" for r in rows)  # never shielded


def test_never_commands_outside_guided_and_resumes(tmp_path, squad, capsys):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0, mode=12)  # LOITER
    comp, done, thread = start(tmp_path, leader, follower)
    try:
        assert wait(lambda: comp.step >= 4)
        assert not follower.got("SET_ATTITUDE_TARGET") and not follower.got("COMMAND_LONG")
        follower.mode = GUIDED
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
    finally:
        done.set()
        thread.join(3)
    said = capsys.readouterr().out
    assert "mode 12: not GUIDED, not commanding" in said and "mode 15: GUIDED, commanding" in said


def test_stops_commanding_when_the_leader_goes_stale(tmp_path, squad, capsys):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0)
    comp, done, thread = start(tmp_path, leader, follower)
    try:
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
        leader.silent = True
        assert wait(lambda: "not commanding any follower" in comp.leader.said.get("stale", ""), 3)
        n = len(follower.got("SET_ATTITUDE_TARGET"))
        time.sleep(0.6)  # three decision steps of the follower's clock
        assert len(follower.got("SET_ATTITUDE_TARGET")) == n
    finally:
        done.set()
        thread.join(3)
    assert "leader: telemetry older than 0.5 s: not commanding any follower" in capsys.readouterr().out


def test_impossible_values_are_counted_not_used(tmp_path, squad):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0)
    leader.corrupt = follower.corrupt = True
    comp, done, thread = start(tmp_path, leader, follower)
    try:
        assert wait(lambda: comp.step >= 3 and comp.leader.t.bad["GLOBAL_POSITION_INT"] >= 2)
    finally:
        done.set()
        thread.join(3)
    assert comp.links[1].t.bad["ATTITUDE"] >= 2
    assert abs(comp.frame.lat0 - math.radians(LAT0)) < 1e-6  # the origin from a valid fix
    text = (tmp_path / "out" / "trajectory.csv").read_text()
    assert "nan" not in text.lower() and "inf" not in text.lower()
    assert all(math.isfinite(roll_of(m)) for m in follower.got("SET_ATTITUDE_TARGET"))


def test_signing_drops_unsigned_vehicles_and_signs_its_commands(tmp_path, squad):
    key = bytes(range(32))
    leader = squad(1, key=key)
    follower = squad(2, north=-20.0, east=-60.0, key=key)
    stranger = squad(3, north=-20.0, east=60.0)  # unsigned: must be ignored
    actor, sim, _, _ = follower_actor("rule")
    specs = [
        VehicleSpec(leader.conn_string, "leader"),
        VehicleSpec(follower.conn_string, "follower"),
        VehicleSpec(stranger.conn_string, "follower", name="stranger"),
    ]
    comp = Companion(specs, actor, sim, tmp_path / "out", cfg=FollowConfig(end_timeout=1.0), key=key)
    done = threading.Event()
    thread = threading.Thread(target=lambda: comp.run(stop=done.is_set), daemon=True)
    thread.start()
    try:
        # the signed follower accepts only signed frames: its commands prove the signature
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
        assert wait(lambda: comp.links[2].channel.rejected >= 10)
    finally:
        done.set()
        thread.join(3)
    assert comp.links[2].t.sysid is None and not stranger.got("SET_ATTITUDE_TARGET")
    assert all(m._signed for m in follower.got("SET_ATTITUDE_TARGET"))


def test_one_shared_link_carries_the_leader_and_the_follower_told_apart_by_system_id(tmp_path, squad):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0, hub=leader)  # on the leader's link, as behind a router
    actor, sim, _, _ = follower_actor("rule")
    link = leader.conn_string
    specs = specs_from_args(f"2@{link}", f"1@{link}", [])
    comp = Companion(specs, actor, sim, tmp_path / "out", cfg=FollowConfig(end_timeout=1.0))
    assert len(comp.channels) == 1 and len(comp.links) == 2
    done = threading.Event()
    thread = threading.Thread(target=lambda: comp.run(stop=done.is_set), daemon=True)
    thread.start()
    try:
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
    finally:
        done.set()
        thread.join(3)
    sent = follower.got("SET_ATTITUDE_TARGET")
    assert all(m.target_system == 2 and m.get_srcSystem() == 2 and m.get_srcComponent() == 191 for m in sent)
    assert not leader.got("SET_ATTITUDE_TARGET")  # the leader is read, never commanded
    assert comp.links[0].t.ready() and comp.links[1].t.ready()  # each vehicle's own telemetry
    assert comp.links[1].t.lat < comp.links[0].t.lat  # the follower's position, not the leader's


def _main(argv, capsys):
    from fwflock.cli import main

    code = main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


def test_refuses_a_vehicle_that_is_not_fixed_wing(tmp_path, squad, capsys):
    leader = squad(1)
    quad = squad(2, mav_type=M.MAV_TYPE_QUADROTOR)
    argv = ["follow", "--self", quad.conn_string, "--leader", leader.conn_string, "--checkpoint", "rule"]
    code, err = _main([*argv, "--end-timeout", "3", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and len(err) == 1 and "not MAV_TYPE_FIXED_WING" in err[0] and "self" in err[0]


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    out = ["--checkpoint", "rule", "--out", str(tmp_path / "o")]
    peer = f"udpout:127.0.0.1:{free_ports()}"
    bad_key = tmp_path / "key"
    bad_key.write_bytes(b"short")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        busy = f"udpin:127.0.0.1:{taken.getsockname()[1]}"
        cases = [
            (["--self", busy, "--leader", peer], "cannot open"),
            (["--self", "nonsense:1:2:3", "--leader", peer], "cannot open"),
            (["--self", peer, "--leader", peer, "--signing-key", str(bad_key)], "exactly 32 bytes"),
            (["--self", peer], "--leader"),
            (["--self", peer, "--leader", peer, "--leader-timeout", "0"], "--leader-timeout"),
            (["--swarm", str(tmp_path / "none.toml")], "cannot read"),
            (["--self", peer, "--leader", peer], "carries 2 vehicles: give each its system id"),
            (["--self", f"0@{peer}", "--leader", peer], "--self must be CONN or SYSID@CONN with SYSID in 1..255"),
        ]
        for args, what in cases:
            code, err = _main(["follow", *args, *out], capsys)
            assert code == 2 and len(err) == 1 and what in err[0], (args, err)


def test_reads_the_swarm_file_of_fwflock_sitl(tmp_path):
    from fwflock.mavlink.companion import read_swarm

    path = tmp_path / "swarm.toml"
    path.write_text(
        'signing_key = "/k"\norigin_lat = 47.0\n\n[[vehicle]]\nsysid = 1\nrole = "leader"\n'
        'companion = "udpout:127.0.0.1:14560"\ngcs = "udpout:127.0.0.1:14561"\n\n'
        '[[vehicle]]\nsysid = 2\nrole = "follower"\ncompanion = "udpout:127.0.0.1:14562"\n'
    )
    specs, key = read_swarm(path)
    assert key == "/k" and [(s.sysid, s.role, s.conn) for s in specs] == [
        (1, "leader", "udpout:127.0.0.1:14560"),
        (2, "follower", "udpout:127.0.0.1:14562"),
    ]


def test_a_signing_key_is_32_bytes_or_64_hex_digits(tmp_path):
    from fwflock.mavlink.signing import load_signing_key as read_key

    raw, hexed = tmp_path / "raw", tmp_path / "hex"
    raw.write_bytes(bytes(range(32)))
    hexed.write_text(bytes(range(32)).hex() + "\n")
    assert read_key(raw) == read_key(hexed) == bytes(range(32))


def test_a_silent_peer_is_dead_reckoned_then_dropped(tmp_path, squad, capsys):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0)
    peer = squad(3, north=-20.0, east=60.0)
    actor, sim, _, _ = follower_actor("rule")
    specs = [
        VehicleSpec(leader.conn_string, "leader", name="leader"),
        VehicleSpec(follower.conn_string, "follower", name="self"),
        VehicleSpec(peer.conn_string, "peer", name="peer 1"),
    ]
    cfg = FollowConfig(leader_timeout=0.5, self_timeout=0.5, peer_timeout=3.0, end_timeout=1.0)
    comp = Companion(specs, actor, sim, tmp_path / "out", cfg=cfg)
    done = threading.Event()
    thread = threading.Thread(target=lambda: comp.run(stop=done.is_set), daemon=True)
    thread.start()
    try:
        assert wait(lambda: comp.step >= 2 and comp.links[2].t.ready())
        peer.silent = True
        assert wait(lambda: "dropped" in comp.links[2].said.get("peer", ""), 4)
        n = len(follower.got("SET_ATTITUDE_TARGET"))
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) > n)  # the follower flies on without it
    finally:
        done.set()
        thread.join(3)
    said = capsys.readouterr().out
    assert "peer 1: telemetry late: dead-reckoned" in said
    assert "peer 1: telemetry older than 3 s: dropped from the others' views" in said
    last = (tmp_path / "out" / "trajectory.csv").read_text().splitlines()[-1]
    assert last.split(",")[1:4] == ["2", "follower", "0"]
    # dead reckoning carries a state forward under eq. (1): 2 s at 15 m/s heading north (x)
    import torch

    moved = comp._reckon(torch.tensor([0.0, 0.0, 0.0, 0.0, 15.0, 0.0]), 2.0)
    assert abs(float(moved[0]) - 30.0) < 1e-3 and abs(float(moved[1])) < 1e-6


def test_stops_commanding_a_follower_whose_own_telemetry_is_stale(tmp_path, squad, capsys):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0)
    comp, done, thread = start(tmp_path, leader, follower)
    try:
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
        follower.silent = True
        assert wait(lambda: "older" in comp.links[1].said.get("stale", ""), 3)
        n = len(follower.got("SET_ATTITUDE_TARGET"))
        time.sleep(0.6)
        assert len(follower.got("SET_ATTITUDE_TARGET")) == n
    finally:
        done.set()
        thread.join(3)
    assert "own telemetry older than 0.5 s: not commanding it" in capsys.readouterr().out


def test_take_guided_asks_once_for_guided(tmp_path, squad):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0, mode=12)
    actor, sim, _, _ = follower_actor("rule")
    specs = [VehicleSpec(leader.conn_string, "leader"), VehicleSpec(follower.conn_string, "follower")]
    comp = Companion(specs, actor, sim, tmp_path / "out", cfg=FollowConfig(end_timeout=1.0), take_guided=True)
    done = threading.Event()
    thread = threading.Thread(target=lambda: comp.run(stop=done.is_set), daemon=True)
    thread.start()
    try:
        assert wait(lambda: follower.got("COMMAND_LONG"))
        follower.mode = GUIDED  # the autopilot switched
        assert wait(lambda: len(follower.got("SET_ATTITUDE_TARGET")) >= 2)
    finally:
        done.set()
        thread.join(3)
    modes = [m for m in follower.got("COMMAND_LONG") if m.command == M.MAV_CMD_DO_SET_MODE]
    assert len(modes) == 1 and modes[0].param1 == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and modes[0].param2 == GUIDED


def test_exits_0_when_the_telemetry_ends_or_on_ctrl_c(tmp_path, squad, capsys):
    leader = squad(1)
    follower = squad(2, north=-20.0, east=-60.0)

    def hush():
        time.sleep(1.0)
        leader.silent = follower.silent = True

    threading.Thread(target=hush, daemon=True).start()
    argv = ["follow", "--self", follower.conn_string, "--leader", leader.conn_string, "--checkpoint", "rule"]
    code, _ = _main([*argv, "--end-timeout", "0.5", "--out", str(tmp_path / "o")], capsys)
    assert code == 0 and follower.got("SET_ATTITUDE_TARGET")
    assert {"trajectory.csv", "decisions.csv", "follow.tlog"} <= {p.name for p in (tmp_path / "o").iterdir()}

    leader.silent = follower.silent = False
    actor, sim, _, _ = follower_actor("rule")
    specs = [VehicleSpec(leader.conn_string, "leader"), VehicleSpec(follower.conn_string, "follower")]
    comp = Companion(specs, actor, sim, tmp_path / "out", cfg=FollowConfig(end_timeout=5.0))

    def ctrl_c() -> bool:
        if comp.step >= 2:
            raise KeyboardInterrupt
        return False

    assert comp.run(stop=ctrl_c) == 0
    assert "interrupted" in capsys.readouterr().out and comp.csv.closed and comp.tlog.closed
    assert len((tmp_path / "out" / "trajectory.csv").read_text().splitlines()) == 1 + 2 * 2


def test_the_drift_is_the_ground_velocity_less_the_airspeed_along_the_heading():
    """Heading east (ArduPilot's yaw 90 deg) at 15 m/s of airspeed, the GPS 15 m/s east and 3 m/s
    north: a 3 m/s wind to the north, +x in fwflock's frame (x north, y west)."""
    t = Telemetry(yaw=math.pi / 2, airspeed=15.0, vn=3.0, ve=15.0)
    dx, dy = drift(t)
    assert dx == pytest.approx(3.0) and dy == pytest.approx(0.0, abs=1e-9)
    t.vn, t.ve = 0.0, 10.0  # a 5 m/s head wind from the east: -y is east, so +5 in y
    assert drift(t) == pytest.approx((0.0, 5.0), abs=1e-9)


@pytest.mark.parametrize("ground", [True, False])
def test_the_shield_predicts_ground_tracks_from_the_vehicles_reported_velocity(tmp_path, squad, ground):
    """Two followers 40 m apart on parallel air tracks (heading north at 15 m/s), the western one's
    GPS 12 m/s faster east than its air track: on ground tracks they meet within the shield's 4 s,
    on air tracks they stay 40 m apart."""
    from fwflock.config import ShieldConfig

    leader, west, east = squad(1), squad(2, north=-100.0, east=-20.0), squad(3, north=-100.0, east=20.0)
    west.drift_east = 12.0
    actor, sim, _, _ = follower_actor("rule")
    specs = [VehicleSpec(leader.conn_string, "leader", name="leader")]
    specs += [VehicleSpec(v.conn_string, "follower") for v in (west, east)]
    cfg = FollowConfig(leader_timeout=0.5, self_timeout=0.5, end_timeout=1.0)
    comp = Companion(specs, actor, sim, tmp_path / "out", ShieldConfig(ground=ground), cfg=cfg)
    done = threading.Event()
    thread = threading.Thread(target=lambda: comp.run(stop=done.is_set), daemon=True)
    thread.start()
    try:
        assert wait(lambda: len(west.got("SET_ATTITUDE_TARGET")) >= 3 and len(east.got("SET_ATTITUDE_TARGET")) >= 3)
    finally:
        done.set()
        thread.join(3)
    rows = [r.split(",") for r in (tmp_path / "out" / "decisions.csv").read_text().splitlines()[1:]]
    shielded = {int(r[2]) for r in rows if r[8] == "1"}  # slots 1 and 2 are the followers
    assert shielded == ({1, 2} if ground else set())
