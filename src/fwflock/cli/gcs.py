"""``fwflock gcs``: the ground control station in the browser."""

from __future__ import annotations

import argparse
from pathlib import Path

from fwflock import checks
from fwflock.cli.common import (
    add_shield,
    link_config,
    shield_config,
)
from fwflock.config import ConfigError


def _gcs_token(args: argparse.Namespace, loopback: bool) -> str | None:
    """The station's token: --token, $FWFLOCK_GCS_TOKEN or a new one; None with --no-token (loopback only)."""
    import os
    import re

    from fwflock.gcs.access import new_token

    given = args.token or os.environ.get("FWFLOCK_GCS_TOKEN") or None
    if args.no_token:
        if args.token:
            raise ConfigError("--token and --no-token: give one of them")
        if not loopback:
            raise ConfigError(f"--no-token is allowed only on a loopback --host (got {args.host})")
        return None
    if given is not None and not re.fullmatch(r"[A-Za-z0-9._~-]{16,256}", given):
        source = "--token" if args.token else "FWFLOCK_GCS_TOKEN"
        raise ConfigError(f"{source} must be 16 to 256 characters of A-Z a-z 0-9 . _ ~ - (got {len(given)} characters)")
    return given or new_token()


def _gcs_record(args: argparse.Namespace) -> Path | None:
    """The folder the flights are recorded to (new or empty), or None with --no-record."""
    import time

    if args.no_record:
        if args.record:
            raise ConfigError("--record and --no-record: give one of them")
        return None
    if args.record:
        folder = Path(args.record)
    else:
        folder = Path("runs/gcs") / time.strftime("%Y%m%d-%H%M%S")
        while folder.exists():
            folder = folder.with_name(folder.name + "+")
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise ConfigError(
            f"--record {folder} is not an empty folder: give a new one (the station never writes over a recording)"
        )
    return folder


def _mavlink_speedup(args: argparse.Namespace) -> float:
    """The vehicles' speedup from ``--vehicles`` (the station's clock follows it); one line on what a
    MAVLink station cannot do."""
    import json

    from fwflock.config import TIME_FACTORS
    from fwflock.gcs.mavlink import read_vehicles
    from fwflock.mavlink.vehicle import require_pymavlink

    require_pymavlink()
    if args.vehicles is None:
        raise ConfigError("--backend mavlink needs --vehicles FILE (the vehicles.json that fwflock sitl writes)")
    speedup = read_vehicles(args.vehicles).get("speedup", 1.0)
    if speedup not in TIME_FACTORS:
        factors = ", ".join(f"{f:g}" for f in TIME_FACTORS)
        raise ConfigError(f"--vehicles {args.vehicles}: speedup {json.dumps(speedup)}; the station keeps pace at "
                          f"{factors} only")  # fmt: skip
    return float(speedup)


def _cmd_gcs(args: argparse.Namespace) -> int:
    import errno
    import socket

    from fwflock.config import GcsConfig, HighFiConfig
    from fwflock.gcs.access import Access, is_loopback

    mavlink = args.backend == "mavlink"
    if mavlink:
        if args.shield or not link_config(args).perfect:
            raise ConfigError("--backend mavlink: the shield and the links are the companions' (fwflock follow)")
        speedup = _mavlink_speedup(args)
    elif args.vehicles is not None or args.signing_key is not None:
        raise ConfigError(f"{'--vehicles' if args.vehicles else '--signing-key'} is for --backend mavlink")
    cfg = GcsConfig(
        followers=0 if mavlink else args.followers, backend=args.backend,
        time_factor=speedup if mavlink else args.time_factor, stick_timeout=args.stick_timeout,
    )  # fmt: skip
    highfi = HighFiConfig(wind_speed=args.wind_speed, wind_from=args.wind_from, turbulence=args.turbulence)
    if not 1 <= args.port <= 65535:
        raise ConfigError(f"--port must be in 1..65535 (got {args.port})")
    if cfg.backend == "jsbsim":
        from fwflock.highfi.uav import require_jsbsim

        require_jsbsim()  # one line when JSBSim is missing
    try:
        family, _, _, _, address = socket.getaddrinfo(args.host, args.port, type=socket.SOCK_STREAM)[0]
    except (OSError, UnicodeError):
        raise ConfigError(f"--host {args.host!r} is not an address or a name this machine can resolve") from None
    loopback = is_loopback(address[0])
    token = _gcs_token(args, loopback)
    for flag, value in (("--certfile", args.certfile), ("--keyfile", args.keyfile)):
        if value is not None and not Path(value).is_file():
            raise ConfigError(f"{flag} {value}: no such file")
    if args.keyfile and not args.certfile:
        raise ConfigError("--keyfile needs --certfile")
    secure = args.certfile is not None
    if not loopback and not secure and not args.insecure:
        raise ConfigError(
            f"--host {args.host} is reachable from the network: give --certfile/--keyfile for TLS, or --insecure "
            "to serve plain http"
        )
    for origin in args.allow_origin:
        if not origin.startswith(("http://", "https://")) or origin.rstrip("/").count("/") != 2:
            raise ConfigError(
                f"--allow-origin must be scheme://host[:port], e.g. https://gcs.example:8765 (got {origin!r})"
            )
    for name in args.allow_host:
        if not name or "/" in name or " " in name or (":" in name and not name.startswith("[")):
            raise ConfigError(f"--allow-host must be a host name or address without scheme or port (got {name!r})")
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as e:
            if e.errno == errno.EADDRNOTAVAIL:
                raise ConfigError(f"--host {args.host} is not an address of this machine: {e.strerror}") from None
            raise ConfigError(f"--port {args.port} on {args.host} cannot be used: {e.strerror}") from None
    record = _gcs_record(args)
    import torch
    import uvicorn

    from fwflock.gcs.live import LiveFlight
    from fwflock.gcs.server import create_app
    from fwflock.gcs.uvicorn_host import uvicorn_config

    torch.set_num_threads(1)
    if mavlink:
        from fwflock.gcs.mavlink import MavlinkFlight
        from fwflock.mavlink.signing import load_signing_key

        key = load_signing_key(args.signing_key) if args.signing_key else None
        flight: LiveFlight = MavlinkFlight(args.vehicles, cfg, key, record=record)
    else:
        flight = LiveFlight(
            args.checkpoint, cfg, highfi, seed=args.seed, shield=shield_config(args), links=link_config(args),
            record=record,
        )  # fmt: skip
    access = Access.for_server(
        args.host, args.port, token, secure=secure, allow_hosts=args.allow_host, allow_origins=args.allow_origin
    )
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::", "") else args.host
    shown = f"[{shown}]" if ":" in shown else shown
    base = f"{'https' if secure else 'http'}://{shown}:{args.port}/"
    url = base if token is None else f"{base}?token={token}"
    if token is None:
        print("fwflock: warning: --no-token: every local user and program can fly the leader")
    if not loopback and not secure:
        print("fwflock: warning: --insecure: the token and every command cross the network in clear text")
    if args.host in ("0.0.0.0", "::"):
        print(
            "fwflock: pages must use one of these names: "
            + ", ".join(sorted(access.hosts))
            + " (--allow-host adds one)"
        )
    flying = flight.links_text() if mavlink else f"followers fly {flight.controller}"
    print(f"ground control station: {url} ({flying}; Ctrl-C stops)")
    if record is not None:
        print(f"recording: {record}/flight-NNN/trajectory.csv, one folder per flight")
    if args.open:
        import threading
        import webbrowser

        threading.Timer(1.0, webbrowser.open, (url,)).start()
    app = create_app(flight, access=access)
    config = uvicorn_config(
        app, args.host, args.port, handshake_timeout=cfg.handshake_timeout, certfile=args.certfile, keyfile=args.keyfile
    )
    uvicorn.Server(config).run()
    return 0


def add_gcs(sub: argparse._SubParsersAction) -> None:
    gc = sub.add_parser("gcs", help="ground control station in the browser: you fly the leader, the squad follows")
    gc.add_argument(
        "--checkpoint", default="semp", help="followers' controller: shipped policy name, policy file, or 'rule'"
    )
    gc.add_argument(
        "--backend", default="kinematic",
        help="kinematic (eq. 1, default), jsbsim (X8s, autopilots) or mavlink (the vehicles of --vehicles)",
    )  # fmt: skip
    gc.add_argument(
        "--vehicles", metavar="FILE",
        help="--backend mavlink: the vehicles.json of the squad (fwflock sitl writes one); the station flies the "
        "leader in GUIDED, their companions the followers",
    )  # fmt: skip
    gc.add_argument("--signing-key", metavar="FILE", help="--backend mavlink: the vehicles' MAVLink 2 signing key")
    gc.add_argument("--followers", type=int, default=6, help="followers at the start (0..20; more join from the page)")
    gc.add_argument(
        "--time-factor", type=float, default=1.0, help="simulated seconds per second at the start: 1 2 5 10"
    )
    gc.add_argument("--seed", type=checks.seed, default=0, help="seed of the spawn positions and the disturbances")
    gc.add_argument("--wind-speed", type=float, default=0.0, help="steady wind for jsbsim [m/s]")
    gc.add_argument("--wind-from", type=float, default=270.0, help="direction the wind blows from [deg]")
    gc.add_argument("--turbulence", default="none", help="jsbsim turbulence: none, light, moderate, severe")
    gc.add_argument("--host", default="127.0.0.1", help="address to serve on (default loopback only)")
    gc.add_argument("--port", type=int, default=8765, help="port (default 8765)")
    gc.add_argument("--open", action="store_true", help="open the page in the default browser")
    gc.add_argument("--token", help="the page's token (default: $FWFLOCK_GCS_TOKEN, else a new random one)")
    gc.add_argument("--no-token", action="store_true", help="no token (loopback only): any local user can fly")
    gc.add_argument(
        "--allow-host", action="append", default=[], metavar="NAME", help="another Host name pages may use (repeatable)"
    )
    gc.add_argument(
        "--allow-origin", action="append", default=[], metavar="URL",
        help="another page origin for the WebSocket, scheme://host[:port] (repeatable)",
    )  # fmt: skip
    gc.add_argument("--certfile", help="TLS certificate (PEM): serve https and wss")
    gc.add_argument("--keyfile", help="TLS private key (PEM), if not in --certfile")
    gc.add_argument("--insecure", action="store_true", help="allow plain http on a non-loopback --host")
    gc.add_argument(
        "--stick-timeout", type=float, default=3.0,
        help="seconds without a live stick holder before wings level at mid airspeed",
    )  # fmt: skip
    gc.add_argument("--record", metavar="DIR", help="record every flight here (new or empty; default runs/gcs/<time>)")
    gc.add_argument("--no-record", action="store_true", help="keep the flight in memory only")
    add_shield(gc, links=True)
    gc.set_defaults(func=_cmd_gcs)
