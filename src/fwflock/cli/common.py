"""What the commands share: the checks and option groups written once, and the output limits."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path
from typing import Any

from fwflock import checks
from fwflock.config import ConfigError

MAX_FLOCK = 200
"""The most UAVs in one flock a command flies (fly, evaluate, compare, squad)."""


MAX_STEPS = 100_000
"""The most decision steps of one flight."""


EVAL_PAIR_BYTES, EVAL_UAV_BYTES = 640, 4096
"""Memory per UAV pair and per UAV of a flock under evaluation (for the estimate checked before it)."""


LEADER_HELP = (
    "leader: random (the paper's), path (random pre-planned paths), mixture, straight, schedule, or a "
    "leader-suite path: straight_speed gentle s_turns racetrack orbit jsbsim"
)


RETIRED_SETTINGS = {
    "sigma_units": "exploration noise is in absolute action units; half_range does not learn (docs/research/)",
    "leader_setpoint_obs": "the followers see the leader's coming setpoints, as in training since the convention "
    "changed; policy files trained on the flown ones keep it",
}
"""Config fields kept only so that old runs and policy files load and fly as they were trained; ``--set``
refuses them (``experiments/legacy.py`` lets the studies that measured them run again)."""

ALLOW_RETIRED = False
"""Whether ``--set`` accepts :data:`RETIRED_SETTINGS` (set only by ``experiments/legacy.py``)."""


def parse_set(items: list[str]) -> dict[str, Any]:
    """``--set KEY=VALUE ...`` as a dict, values read as Python literals (else kept as strings)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects KEY=VALUE (got {item!r})")
        if key in RETIRED_SETTINGS and not ALLOW_RETIRED:
            raise ConfigError(f"--set {key}: retired, not a setting: {RETIRED_SETTINGS[key]}")
        try:
            out[key] = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            out[key] = raw
    return out


EVAL_CONTROLLERS = ("rule", "zero")


def policy_source(args: argparse.Namespace):
    """(controller, sim, reward, description) from --checkpoint or --controller."""
    from fwflock.config import RewardConfig, SimConfig

    if (args.checkpoint is None) == (args.controller is None):
        raise ConfigError("give exactly one of --checkpoint PATH or --controller {rule,zero}")
    if args.checkpoint is not None:
        from fwflock.eval.evaluate import as_controller
        from fwflock.eval.policy import load_policy

        pol = load_policy(args.checkpoint)
        what = pol.name if pol.name.startswith(pol.net.embedding) else f"{pol.name} ({pol.net.embedding})"
        return as_controller(pol.actor), pol.sim, pol.reward, what
    from fwflock.eval.evaluate import as_controller
    from fwflock.eval.rule import rule_controller

    sim, reward = SimConfig(), RewardConfig()
    ctrl = rule_controller(sim, reward) if args.controller == "rule" else as_controller(None)
    return ctrl, sim, reward, f"{args.controller} controller"


def cells_bar(total: int, off: bool):
    """A progress bar over (policy, leader, n) cells, on stderr so that the tables on stdout stay clean."""
    from tqdm import tqdm

    return tqdm(total=total, unit="cell", disable=off, dynamic_ncols=True)


def describe(links) -> str:
    commands = "; the station's commands to every follower" if links.commands else ""
    return f"delay {links.delay} step(s), loss {links.loss:g}, position noise {links.position_noise:g} m{commands}"


def evaluation_args(args: argparse.Namespace) -> tuple[tuple[str, ...], Path | None]:
    """Check evaluate's and compare's shared options; returns (leaders, --json path or None)."""
    import torch

    check_grid(args, "this evaluation")
    torch.set_num_threads(args.threads)
    return leader_names(args.leader), (Path(args.json) if args.json else None)


def check_grid(args: argparse.Namespace, what: str, workers: bool = False) -> None:
    """Check an evaluation grid's ``--followers``, ``--episodes``, ``--steps`` (and ``--workers``), and
    that its largest cell, ``what`` in the message, fits in memory."""
    if not args.followers or min(args.followers) < 1 or max(args.followers) > MAX_FLOCK:
        raise ConfigError(f"--followers must be integers in [1, {MAX_FLOCK}] (got {args.followers})")
    counts = [("--episodes", args.episodes, 100_000), ("--steps", args.steps, MAX_STEPS)]
    for flag, val, hi in counts + ([("--workers", args.workers, 256)] if workers else []):
        if not 1 <= val <= hi:
            raise ConfigError(f"{flag} must be in [1, {hi}] (got {val})")
    checks.memory(evaluation_bytes(max(args.followers), args.episodes), what)


def evaluation_bytes(n: int, episodes: int) -> int:
    """An estimate of what evaluating ``episodes`` flocks of ``n`` followers holds in memory: they fly
    as one batch, so the pairwise observations of every flock are held at once."""
    return episodes * ((n + 1) ** 2 * EVAL_PAIR_BYTES + (n + 1) * EVAL_UAV_BYTES)


def add_shield(p: argparse.ArgumentParser, links: bool = False, switch: bool = True) -> None:
    from fwflock.config import REACTS, ShieldConfig

    d = ShieldConfig()
    if switch:
        p.add_argument("--shield", action="store_true", help="the separation shield between policy and followers")
    p.add_argument("--shield-margin", type=float, default=d.margin, help="predicted approach that triggers it [m]")
    p.add_argument("--shield-horizon", type=float, default=d.horizon, help="its prediction horizon [s]")
    p.add_argument(
        "--shield-stale-margin", type=float, default=d.stale_margin, help="margin added per step of a state's age [m]"
    )
    p.add_argument(
        "--shield-react", choices=REACTS, default=d.react,
        help="doubt the others' coming action in the manoeuvre (fallback), also in taking over (always), "
        "or not (off); see ShieldConfig.react",
    )  # fmt: skip
    p.add_argument(
        "--shield-ground", action=argparse.BooleanOptionalAction, default=d.ground,
        help="predict ground tracks from each follower's drift where it is known (default: on; "
        "--no-shield-ground: eq. (1) alone)",
    )  # fmt: skip
    p.add_argument(
        "--shield-drift-error", type=float, default=d.drift_error,
        help="with ground tracks, margin added per second ahead for the drift's error [m/s]",
    )  # fmt: skip
    if links:
        add_links(p)


def add_wind(p: argparse.ArgumentParser) -> None:
    """``--wind`` and ``--gusts``: the kinematic model's wind (ScenarioConfig.wind_max, gust_sigma)."""
    p.add_argument(
        "--wind", type=float, default=0.0,
        help="steady wind per flock, speed uniform in [0, WIND] m/s, direction uniform (default 0: the paper's calm)",
    )  # fmt: skip
    p.add_argument("--gusts", type=float, default=0.0, help="gusts per UAV and axis, s.d. [m/s] (gust_sigma)")


def scenario_config(args: argparse.Namespace):
    """The test flocks' ScenarioConfig with ``--wind`` and ``--gusts`` (validated)."""
    from fwflock.config import ScenarioConfig

    return ScenarioConfig(wind_max=args.wind, gust_sigma=args.gusts)


def describe_wind(args: argparse.Namespace) -> str:
    """``, wind up to W m/s, gusts S m/s`` for a table's heading, or nothing in calm air."""
    return f", wind up to {args.wind:g} m/s, gusts {args.gusts:g} m/s" if args.wind or args.gusts else ""


def add_links(p: argparse.ArgumentParser) -> None:
    p.add_argument("--delay", type=int, default=0, help="radio link delay [steps]")
    p.add_argument("--loss", type=float, default=0.0, help="radio packet loss probability [0, 1)")
    p.add_argument("--position-noise", type=float, default=0.0, help="noise on received positions, s.d. [m]")
    p.add_argument("--no-dead-reckoning", action="store_true", help="use received states as they are")
    add_intent(p)


def add_intent(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--intent", action=argparse.BooleanOptionalAction, default=True,
        help="packets carry the setpoints each follower chose (default: on)",
    )  # fmt: skip
    p.add_argument(
        "--commands", action=argparse.BooleanOptionalAction, default=True,
        help="the station sends the leader's commands to every follower as it flies them (default: on; "
        "--no-commands: the paper's relay, the followers hear them in the leader's broadcast)",
    )  # fmt: skip


SHIELD_CONFIG = None
"""The config type that ``--shield`` builds (None: :class:`fwflock.config.ShieldConfig`); the
research variants in ``experiments/shield_research.py`` put theirs here."""


def shield_config(args: argparse.Namespace):
    """The ShieldConfig that ``--shield`` asks for, or None (validated either way)."""
    from fwflock.config import ShieldConfig

    cfg = (SHIELD_CONFIG or ShieldConfig)(
        margin=args.shield_margin,
        horizon=args.shield_horizon,
        stale_margin=args.shield_stale_margin,
        react=args.shield_react,
        ground=args.shield_ground,
        drift_error=args.shield_drift_error,
    )
    return cfg if getattr(args, "shield", True) else None


def link_config(args: argparse.Namespace):
    from fwflock.config import LinkConfig

    return LinkConfig(
        delay=args.delay,
        loss=args.loss,
        position_noise=args.position_noise,
        dead_reckoning=not args.no_dead_reckoning,
        intent=args.intent,
        commands=args.commands,
    )


def leader_names(names: list[str], suite: bool = True) -> tuple[str, ...]:
    """``--leader`` names, with ``suite`` expanded to the leader suite; unknown names exit 2."""
    from fwflock.sim.leaders import LEADER_SUITE, LEADERS

    if not suite and "suite" in names:
        raise ConfigError("--leader must name one leader here, not 'suite' (use fwflock evaluate or compare)")
    out: list[str] = []
    for name in names:
        if name != "suite" and name not in LEADERS:
            accepted = sorted(LEADERS) + (["suite"] if suite else [])
            raise ConfigError(f"--leader must be one of {accepted} (got {name!r})")
        for n in LEADER_SUITE if name == "suite" else (name,):
            if n not in out:
                out.append(n)
    return tuple(out)


def add_set(parser: argparse.ArgumentParser, configs: str) -> None:
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override any {configs} field, e.g. --set noise_xy=0 (repeatable)",
    )


def add_source(parser: argparse.ArgumentParser) -> None:
    """--checkpoint or --controller: what flies the followers (see :func:`policy_source`)."""
    parser.add_argument(
        "--checkpoint", help="policy file, run folder, actor.safetensors, or a shipped policy name (semp)"
    )
    parser.add_argument("--controller", choices=EVAL_CONTROLLERS, help="a non-learned controller instead")


def add_force(p: argparse.ArgumentParser) -> None:
    """``--force`` on a command that writes outputs (:mod:`fwflock.outputs`)."""
    p.add_argument("--force", action="store_true", help="overwrite outputs that this command did not write before")
