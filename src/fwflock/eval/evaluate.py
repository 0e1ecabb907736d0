"""The paper's test protocol (Sec. IV-B): average reward and collision rate over many flocks at once.

Per episode (one flock of n followers flown for T steps with deterministic actions):

- reward: eq. (9), the mean of eq. (8) over the follower-steps;
- collision rate: the percentage of follower-steps whose nearest other follower is closer than
  ``RewardConfig.collision_distance`` (2 m), the paper's metric;
- pair collision rate: the percentage of follower-pair-steps closer than that distance;
- mean rho: the mean distance of the followers to the leader [m];
- annulus fraction: the fraction of follower-steps with d1 <= rho <= d2. Information only: eq. (7)
  penalises followers within d1 of each other, so with many followers the best policies keep some
  of them outside the annulus, and the reward is the measure of quality.

Each is reported as its mean and variance over episodes (:func:`summarize`). The leader is any
registered leader (``ScenarioConfig.leader``); :data:`~fwflock.sim.leaders.LEADER_SUITE` lists the
leader suite.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from fwflock.config import ConfigError, LinkConfig, RewardConfig, ScenarioConfig, ShieldConfig, SimConfig
from fwflock.eval.rollout import Controller, zero_controller
from fwflock.mdp.env import FlockEnv
from fwflock.safety.links import Links
from fwflock.safety.shield import Shield, relative_drift
from fwflock.sim.kinematics import PSI


class EvalResult(NamedTuple):
    """Per-episode metrics, each ``[E]`` (one flock per episode)."""

    reward: Tensor
    """Mean reward per follower per step, eq. (9) for one episode."""
    collision_rate: Tensor
    """Percentage of follower-steps whose nearest other follower is closer than the collision distance."""
    pair_collision_rate: Tensor
    """Percentage of follower-pair-steps closer than the collision distance."""
    mean_rho: Tensor
    """Mean distance of the followers to the leader over the follower-steps [m]."""
    annulus_fraction: Tensor
    """Fraction of follower-steps with d1 <= rho <= d2."""
    shield_rate: Tensor
    """Fraction of follower-steps whose action the separation shield replaced (0 without one)."""


class CollisionEvent(NamedTuple):
    """A pair of followers closer than the collision distance after a step
    (``evaluate_policy(events=...)``)."""

    step: int
    """The step (0-based) at whose end the pair was this close."""
    flock: int
    pair: tuple[int, int]
    """The two follower slots, the lower first."""
    distance: float
    """Their distance after the step [m]."""
    before: float
    """Their distance when they chose the step's actions [m]."""
    shielded: tuple[bool, bool]
    """Whether the separation shield replaced each one's action in that step."""
    age: tuple[int, int] | None
    """Link ages when they chose: of the second's state at the first, and of the first's at the
    second [steps]; None on perfect links."""


METRICS = ("reward", "collision_rate", "pair_collision_rate", "mean_rho", "annulus_fraction", "shield_rate")


def close_pairs(pos: Tensor, active: Tensor, distance: float) -> tuple[Tensor, Tensor]:
    """Per flock, (pairs of active followers closer than ``distance``, pairs of active followers).

    Args:
        pos: ``[E, N, 2]`` follower positions.
        active: ``[E, N]`` bool.
        distance: the collision distance [m].
    """
    d, pair = _pairs(pos, active)
    return (pair & (d < distance)).sum((1, 2)), pair.sum((1, 2))


def _pairs(pos: Tensor, active: Tensor) -> tuple[Tensor, Tensor]:
    """``[E, N, N]`` distances between followers ``pos [E, N, 2]``, and which entries are pairs of
    active followers (each pair once, the lower slot first)."""
    n = pos.shape[1]
    upper = torch.ones(n, n, dtype=torch.bool, device=pos.device).triu(1)
    return torch.cdist(pos, pos), active[:, :, None] & active[:, None, :] & upper


def as_controller(policy: nn.Module | Controller | None) -> Controller:
    """An actor (``forward(s_e, s_o, mask)``), a controller (``f(obs)``), or None for a = 0."""
    if policy is None:
        return zero_controller
    if isinstance(policy, nn.Module):
        return lambda obs: policy(obs.s_e, obs.s_o, obs.s_o_mask)
    return policy


def evaluate_policy(
    policy: nn.Module | Controller | None,
    n_followers: int,
    episodes: int = 200,
    steps: int = 180,
    seed: int = 0,
    sim: SimConfig | None = None,
    reward: RewardConfig | None = None,
    *,
    scenario: ScenarioConfig | None = None,
    leader: str | None = None,
    shield: ShieldConfig | None = None,
    links: LinkConfig | None = None,
    events: list[CollisionEvent] | None = None,
) -> EvalResult:
    """Fly ``episodes`` flocks of ``n_followers`` for ``steps`` steps with deterministic actions.

    All episodes run as one batch of flocks; a given ``seed`` gives every policy the same initial
    flocks and leader commands (the leader and the disturbances draw from the env's generator in the
    same order whatever the followers do, and whichever ``SimConfig.leader_setpoint_obs``).
    ``policy=None`` holds a = 0 (a do-nothing baseline). ``leader`` overrides ``scenario.leader``.
    ``shield`` puts the separation shield (:mod:`fwflock.safety.shield`) between the policy and the
    followers; ``links`` builds each follower's observation from what its radio links delivered
    (:mod:`fwflock.safety.links`, seeded with ``seed``), while rewards and metrics use the truth.
    ``events``: a list to which every pair-step closer than the collision distance is appended as a
    :class:`CollisionEvent`, to see where the collisions behind the counts come from.
    """
    for name, value in (("episodes", episodes), ("steps", steps), ("n_followers", n_followers)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"evaluate_policy: {name} must be an integer >= 1 (got {value!r})")
    act = as_controller(policy)
    reward = reward or RewardConfig()
    sc = dataclasses.replace(
        scenario or ScenarioConfig(), min_followers=n_followers, max_followers=n_followers, max_steps=steps
    )
    if leader is not None:
        sc = dataclasses.replace(sc, leader=leader)
    env = FlockEnv(episodes, sim, sc, reward, seed=seed)
    obs = env.reset()
    guard = Shield.build(env.flock.sim_cfg, shield) if shield is not None else None
    radio = Links(links, seed=seed) if links is not None and not links.perfect else None
    if radio is not None:
        radio.reset(env.flock)
        obs = radio.observe(env.flock)
    f64 = torch.float64
    total, coll, count = (torch.zeros(episodes, dtype=f64) for _ in range(3))
    close, pairs = torch.zeros(episodes, dtype=f64), torch.zeros(episodes, dtype=f64)
    rho_sum, inside = torch.zeros(episodes, dtype=f64), torch.zeros(episodes, dtype=f64)
    shielded = torch.zeros(episodes, dtype=f64)
    with torch.no_grad():
        for t in range(steps):
            a = act(obs)
            over = None
            if guard is not None:
                drift = None
                if env.flock.windy:  # ground tracks from the wind each follower flew in over the last step
                    fl = env.flock
                    drift = relative_drift(fl.flown_wind[:, 1:], fl.state[:, 1:, PSI])
                a, over = guard(obs, a, None if radio is None else radio.others_age(), drift)
                shielded += over.to(f64).sum(1)
            before = env.flock.state[:, 1:, :2].clone() if events is not None else None
            age = radio.age.clone() if events is not None and radio is not None else None
            res = env.step(a)
            acted = res.acted.to(f64)
            total += (res.reward.total.to(f64) * acted).sum(1)
            coll += (res.reward.collided.to(f64) * acted).sum(1)
            count += acted.sum(1)
            rho = res.reward.rho.to(f64)
            rho_sum += (rho * acted).sum(1)
            inside += (((rho >= reward.d1) & (rho <= reward.d2)).to(f64) * acted).sum(1)
            c, p = close_pairs(env.flock.state[:, 1:, :2], res.acted, reward.collision_distance)
            close += c
            pairs += p
            if events is not None and bool(c.any()):
                pos = env.flock.state[:, 1:, :2]
                events += _events(t, before, pos, res.acted, reward.collision_distance, over, age)
            obs = res.obs if radio is None else radio.observe(env.flock)
    return EvalResult(
        reward=total / count.clamp(min=1),
        collision_rate=100 * coll / count.clamp(min=1),
        pair_collision_rate=100 * close / pairs.clamp(min=1),
        mean_rho=rho_sum / count.clamp(min=1),
        annulus_fraction=inside / count.clamp(min=1),
        shield_rate=shielded / count.clamp(min=1),
    )


def _events(
    t: int, before: Tensor, pos: Tensor, active: Tensor, distance: float, over: Tensor | None, age: Tensor | None
) -> list[CollisionEvent]:
    """The :class:`CollisionEvent` of step ``t``: positions ``[E, N, 2]`` at the decision and after;
    ``over [E, N]`` whom the shield overrode (None: no shield); ``age [E, N, 1+N]`` as in
    :attr:`fwflock.safety.links.Links.age` (slot 0 the leader)."""
    if over is None:
        over = torch.zeros_like(active)
    d, pair = _pairs(pos, active)
    d0 = torch.cdist(before, before)
    hit = pair & (d < distance)
    out = []
    for b, i, j in hit.nonzero().tolist():
        ages = None if age is None else (int(age[b, i, 1 + j]), int(age[b, j, 1 + i]))
        out.append(
            CollisionEvent(
                t, b, (i, j), float(d[b, i, j]), float(d0[b, i, j]), (bool(over[b, i]), bool(over[b, j])), ages
            )
        )
    return out


def summarize(result: EvalResult) -> dict[str, float]:
    """Mean and variance over episodes of each metric (the ``results`` rows of ``fwflock evaluate``)."""
    out: dict[str, float] = {}
    for name in METRICS:
        x = getattr(result, name)
        out[f"{name}_mean"] = float(x.mean())
        out[f"{name}_var"] = float(x.var()) if x.numel() > 1 else 0.0
    return out


def evaluate_table(
    policy: nn.Module | Controller | None,
    followers: list[int],
    episodes: int = 200,
    steps: int = 180,
    seed: int = 0,
    sim: SimConfig | None = None,
    reward: RewardConfig | None = None,
    leaders: tuple[str, ...] = ("random",),
    *,
    shield: ShieldConfig | None = None,
    links: LinkConfig | None = None,
    scenario: ScenarioConfig | None = None,
    on_cell: Callable[[], object] | None = None,
    per_episode: bool = False,
) -> list[dict[str, Any]]:
    """:func:`evaluate_policy` for each leader and each n: the ``results`` rows of ``fwflock evaluate``
    (``scenario``: the test flocks' settings, e.g. their wind; each leader overrides its leader).
    ``on_cell`` is called after each (leader, n), for a progress bar. ``per_episode`` adds each row's
    per-flock values of every metric (``row["per_episode"][metric]``, a list), for intervals over seeds."""
    rows = []
    for name in leaders:
        for n in followers:
            res = evaluate_policy(
                policy, n, episodes, steps, seed, sim, reward,
                scenario=scenario, leader=name, shield=shield, links=links,
            )  # fmt: skip
            rows.append({"leader": name, "followers": n, "episodes": episodes, "steps": steps, **summarize(res)})
            if per_episode:
                rows[-1]["per_episode"] = {m: getattr(res, m).tolist() for m in METRICS}
            if on_cell is not None:
                on_cell()
    return rows


def format_table(rows: list[dict[str, float | int | str]]) -> str:
    """A markdown table of :func:`evaluate_table` rows (mean ± standard deviation over episodes)."""
    lines = [
        "| leader | n | episodes | steps | reward | collision rate [%] | pair collision rate [%] | mean rho [m] "
        "| in [d1, d2] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [
            f"{r[f'{k}_mean']:.{d}f} ± {r[f'{k}_var'] ** 0.5:.{d}f}"
            for k, d in (
                ("reward", 1),
                ("collision_rate", 3),
                ("pair_collision_rate", 4),
                ("mean_rho", 1),
                ("annulus_fraction", 2),
            )
        ]
        lines.append(
            f"| {r.get('leader', 'random')} | {r['followers']} | {r['episodes']} | {r['steps']} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines)


def format_comparison(results: dict[str, list[dict[str, float | int | str]]], metric: str, digits: int) -> str:
    """One markdown table of ``metric``'s mean: a row per (leader, n), a column per policy."""
    names = list(results)
    lines = ["| leader | n | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    first = results[names[0]]
    for k, row in enumerate(first):
        cells = [f"{results[nm][k][f'{metric}_mean']:.{digits}f}" for nm in names]
        lines.append(f"| {row['leader']} | {row['followers']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
