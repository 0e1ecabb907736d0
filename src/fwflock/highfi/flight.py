"""The transfer test (paper Sec. IV-C): a trained policy flies X8s in JSBSim, unchanged and decentralized.

A leader flies a pre-planned roll-setpoint schedule with random airspeed changes; the followers start
where the kinematic environment would spawn them (``ScenarioConfig``) and, once per decision step
(``SimConfig.dt``, 1 s), each one builds its own observation (eqs. 2-3) from the states it receives,
runs the policy on it alone, turns the action into roll and airspeed setpoints (eqs. 4-5), and
hands them to its autopilot, which JSBSim flies at ``HighFiConfig.jsbsim_rate``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from fwflock.config import HighFiConfig, LinkConfig, RewardConfig, ScenarioConfig, ShieldConfig, SimConfig
from fwflock.eval.follower import decide_each
from fwflock.eval.rollout import Flight
from fwflock.highfi.uav import X8, LocalFrame
from fwflock.mdp.env import FlockEnv
from fwflock.mdp.observation import observe
from fwflock.mdp.reward import compute_reward
from fwflock.safety.links import Links
from fwflock.safety.shield import Shield, relative_drift
from fwflock.sim.kinematics import PSI, action_bounds, action_to_setpoint

Actor = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""``(s_e [1, 9], s_o [1, J, 5], mask [1, J]) -> action [1, 2]``: a PyTorch or ONNX actor."""


@dataclass
class HighFiFlight:
    """A recorded JSBSim flight, one row per decision step, plus what only JSBSim knows."""

    flight: Flight
    altitude: np.ndarray
    """``[T+1, 1+N]`` altitudes [m]."""
    wall_s: float
    """Wall time of the flight (JSBSim, autopilots and policy) [s]."""
    duration: float
    """Simulated time [s]."""

    @property
    def real_time_factor(self) -> float:
        return self.duration / self.wall_s


def leader_setpoints(cfg: HighFiConfig, sim: SimConfig, steps: int, seed: int) -> np.ndarray:
    """``[steps, 2]`` leader (phi_d [rad], v_d [m/s]): the roll schedule, and a new random speed
    in [v_min, v_max] every ``leader_segment`` seconds."""
    rng = np.random.default_rng(seed)
    seg = max(1, round(cfg.leader_segment / sim.dt))
    n_seg = -(-steps // seg)
    rolls = np.radians(np.resize(np.array(cfg.leader_roll_schedule, dtype=float), n_seg))
    speeds = rng.uniform(sim.v_min, sim.v_max, n_seg)
    k = np.arange(steps) // seg
    return np.stack([rolls[k], speeds[k]], axis=1)


def _initial_states(cfg: HighFiConfig, sim: SimConfig, scenario: ScenarioConfig, seed: int) -> np.ndarray:
    """``[1+N, 6]`` leader and follower states drawn as the kinematic environment spawns them."""
    sc = dataclasses.replace(scenario, min_followers=cfg.followers, max_followers=cfg.followers)
    env = FlockEnv(1, sim, sc, seed=seed)
    env.reset()
    return env.flock.state[0].detach().cpu().double().numpy()


def fly_highfi(
    actor: Actor,
    cfg: HighFiConfig | None = None,
    sim: SimConfig | None = None,
    reward: RewardConfig | None = None,
    scenario: ScenarioConfig | None = None,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    shield: ShieldConfig | None = None,
    links: LinkConfig | None = None,
) -> HighFiFlight:
    """Fly one JSBSim flight of ``cfg.duration`` seconds with ``actor`` on every follower
    (behind the separation shield, :mod:`fwflock.safety.shield`, with ``shield``; each follower
    observing through the radio links of :mod:`fwflock.safety.links`, seeded with ``seed``, with ``links``)."""
    cfg, sim = cfg or HighFiConfig(), sim or SimConfig()
    reward, scenario = reward or RewardConfig(), scenario or ScenarioConfig()
    steps = round(cfg.duration / sim.dt)
    init = _initial_states(cfg, sim, scenario, seed)
    frame = LocalFrame()
    uavs = [
        X8(
            frame,
            float(s[0]),
            float(s[1]),
            float(s[2]),
            float(s[4]),
            cfg.altitude,
            cfg.jsbsim_rate,
            cfg.wind_speed,
            cfg.wind_from,
            cfg.turbulence,
            seed=seed * 101 + i,
            wind_ramp=cfg.wind_ramp,
        )
        for i, s in enumerate(init)
    ]
    lead_sp = leader_setpoints(cfg, sim, steps, seed)
    high = torch.tensor(action_bounds(sim))  # the action box (a_r, a_v), Sec. II-C-2
    n = cfg.followers
    active = torch.ones(1, n, dtype=torch.bool)
    states, alts, shielded = [], [], []
    guard = Shield.build(sim, shield) if shield is not None else None
    noise = np.random.default_rng([seed, 33])  # the drift estimates' own stream: flights stay as they were
    radio = Links(links, seed=seed) if links is not None and not links.perfect else None

    def read() -> torch.Tensor:
        rows = [(*u.state(), 0.0) for u in uavs]
        alts.append([u.altitude for u in uavs])
        return torch.tensor(rows, dtype=torch.float32)  # [1+N, 6]; column P (roll rate) unused here

    t0 = time.perf_counter()
    now = read()
    states.append(now[:, :5].numpy())
    preview = sim.leader_setpoint_obs == "coming"
    flown = now[0, [3, 4]]  # before the first step the leader "flew" its initial roll and airspeed
    flown_sp = now[:, [3, 4]].clone()  # and every UAV its own (the setpoints the links' intents carry)
    for k in range(steps):
        lsp = torch.tensor(lead_sp[k], dtype=torch.float32)
        uavs[0].set_setpoints(float(lsp[0]), float(lsp[1]))
        # s_6^e, s_9^e (eq. 2): the setpoints the leader broadcasts before this step, or those it flew
        # in the last one, as the policy was trained (SimConfig.leader_setpoint_obs).
        shown = lsp if preview else flown
        obs = observe(now[None, 0], shown[None], now[None, 1:], active)
        if radio is not None:  # what each follower received instead of the truth
            obs = radio.observe_squad(now, shown, active[0], sim, flown_sp)
        acts = decide_each(actor, obs, high)  # each follower decides alone, from its own view
        if guard is not None:  # each row uses only that follower's own observation
            drift = None
            if guard.cfg.ground:  # each follower's drift as its autopilot reports it, with noise
                est = np.array([u.drift() for u in uavs[1:]]) + noise.normal(0.0, cfg.drift_noise, (n, 2))
                drift = relative_drift(torch.tensor(est[None], dtype=torch.float32), now[None, 1:, PSI])
            acts, over = guard(obs, acts, None if radio is None else radio.others_age(), drift)
            shielded.append(over[0].numpy())
        for i in range(n):
            phi_d, v_d = action_to_setpoint(now[1 + i], acts[0, i], sim).tolist()
            uavs[1 + i].set_setpoints(phi_d, v_d)
            flown_sp[1 + i] = torch.tensor([phi_d, v_d])
        for u in uavs:
            u.run(sim.dt)
        now = read()
        states.append(now[:, :5].numpy())
        flown = lsp
        if progress is not None:
            progress(k + 1, steps)
    wall = time.perf_counter() - t0
    flight = score_flight(np.stack(states), lead_sp, reward, np.stack(shielded) if guard is not None else None)
    return HighFiFlight(flight, np.array(alts), wall, steps * sim.dt)


def score_flight(
    states: np.ndarray, leader_setpoints: np.ndarray, reward: RewardConfig | None = None, shielded=None
) -> Flight:
    """A :class:`Flight` of every follower from ``states`` ``[T+1, 1+N, 5]`` (x, y, psi, phi, v, one row
    per decision step, the leader first) and the leader's setpoints ``[>= T, 2]`` of each step: the
    reward of step k (eqs. 6-8) is that of the states after it, with the setpoints it flew."""
    reward = reward or RewardConfig()
    t1, n = states.shape[0], states.shape[1] - 1
    full = torch.zeros(t1, n + 1, 6)
    full[..., :5] = torch.as_tensor(states, dtype=torch.float32)
    lsp = torch.as_tensor(np.asarray(leader_setpoints[: t1 - 1]), dtype=torch.float32)
    active = torch.ones(t1 - 1, n, dtype=torch.bool)
    r = compute_reward(observe(full[1:, 0], lsp, full[1:, 1:], active), reward)  # steps as a batch
    return Flight(
        states=np.asarray(states),
        active=np.ones((t1, n), dtype=bool),
        reward=r.total.numpy(),
        collided=r.collided.numpy(),
        shielded=shielded,
    )


__all__ = ["HighFiFlight", "fly_highfi", "leader_setpoints", "score_flight"]
