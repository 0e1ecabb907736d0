"""``fwflock follow``: the follower companion that flies ArduPlane followers in GUIDED (fwflock.mavlink.companion)."""

from __future__ import annotations

import argparse
from pathlib import Path

from fwflock.cli.common import add_force, add_shield, shield_config
from fwflock.config import ConfigError


def _cmd_follow(args: argparse.Namespace) -> int:
    try:
        import pymavlink  # noqa: F401
    except ModuleNotFoundError:
        raise ConfigError("fwflock follow needs pymavlink: pip install pymavlink") from None
    from fwflock.mavlink.companion import Companion, FollowConfig, read_swarm, specs_from_args
    from fwflock.mavlink.signing import load_signing_key

    if args.swarm is not None:
        if args.self_conn or args.leader or args.peer:
            raise ConfigError("give --swarm FILE or --self/--leader/--peer, not both")
        specs, swarm_key = read_swarm(args.swarm)
        args.signing_key = args.signing_key or swarm_key
    else:
        if not (args.self_conn and args.leader):
            raise ConfigError("give --self CONN and --leader CONN (or --swarm FILE)")
        specs = specs_from_args(args.self_conn, args.leader, args.peer)
    cfg = FollowConfig(
        leader_timeout=args.leader_timeout,
        peer_timeout=args.peer_timeout,
        self_timeout=args.self_timeout,
        end_timeout=args.end_timeout,
        aspd_error_scale=args.aspd_error_scale,
        stream_hz=args.stream_hz,
    )
    key = load_signing_key(args.signing_key) if args.signing_key else None
    shield = shield_config(args)
    from fwflock.eval.follower import follower_actor

    onnx = Path(args.out) / "policy.onnx" if args.onnx else None
    actor, sim, _, name = follower_actor(args.checkpoint, onnx)
    companion = Companion(specs, actor, sim, args.out, shield, cfg, key, args.take_guided)
    flown = sum(s.role == "follower" for s in specs)
    print(f"follow: {name} flies {flown} follower(s) behind the leader; Ctrl-C ends", flush=True)
    return companion.run()


def add_follow(sub: argparse._SubParsersAction) -> None:
    from fwflock.mavlink.companion import FollowConfig

    d = FollowConfig()
    p = sub.add_parser(
        "follow", help="companion: fly ArduPlane followers in GUIDED over MAVLink behind a leader (one per follower)"
    )
    p.add_argument(
        "--self", dest="self_conn", metavar="CONN",
        help="this follower's MAVLink connection (pymavlink string); SYSID@CONN for a vehicle on a shared link",
    )  # fmt: skip
    p.add_argument("--leader", metavar="CONN", help="the leader's MAVLink connection (or SYSID@CONN)")
    p.add_argument(
        "--peer", action="append", default=[], metavar="CONN",
        help="another follower's connection, or SYSID@CONN (repeatable)",
    )  # fmt: skip
    p.add_argument(
        "--swarm", metavar="FILE", help="a swarm TOML ([[vehicle]] sysid, role, companion): fly every follower"
    )
    p.add_argument(
        "--checkpoint", default="semp", help="followers' controller: shipped policy name, policy file, or 'rule'"
    )
    p.add_argument("--onnx", action="store_true", help="run the policy on ONNX Runtime (exported to --out)")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key (32 bytes): sign, and drop unsigned")
    p.add_argument("--take-guided", action="store_true", help="ask each follower for GUIDED once at start")
    p.add_argument("--leader-timeout", type=float, default=d.leader_timeout, help="stale leader: stop commanding [s]")
    p.add_argument(
        "--peer-timeout", type=float, default=d.peer_timeout, help="stale peer: dead-reckoned, then dropped [s]"
    )
    p.add_argument(
        "--self-timeout", type=float, default=d.self_timeout, help="stale own vehicle: stop commanding it [s]"
    )
    p.add_argument("--end-timeout", type=float, default=d.end_timeout, help="every link silent this long: exit 0 [s]")
    p.add_argument(
        "--aspd-error-scale", type=float, default=d.aspd_error_scale,
        help="m/s per unit of NAV_CONTROLLER_OUTPUT.aspd_error: 0.01 for ArduPlane (it sends cm/s), "
        "1 for a vehicle that sends m/s as the message definition says",
    )  # fmt: skip
    p.add_argument(
        "--stream-hz", type=float, default=d.stream_hz,
        help="ask each vehicle for its state messages at this rate (MAV_CMD_SET_MESSAGE_INTERVAL; 0: leave them)",
    )  # fmt: skip
    p.add_argument("--out", required=True, help="folder for trajectory.csv, decisions.csv and follow.tlog")
    add_shield(p)
    add_force(p)
    p.set_defaults(func=_cmd_follow)
