"""A live flight for the ground control station: the operator flies the leader, the policy the squad.

The leader tracks the roll and airspeed setpoints the operator sets (Sec. II-A: "remotely controlled
by a human operator via a ground control station"). Once per decision step (``SimConfig.dt``) each
follower builds its own observation (eqs. 2-3) from the states it receives, runs the controller on it
alone, and turns the action into setpoints (eqs. 4-5), as in ``fwflock highfi``. The backend flies
them: eq. (1) with its disturbances, or X8s with their autopilots in JSBSim. Followers join (spawned
as the kinematic environment spawns them, :func:`~fwflock.sim.flock.spawn_followers`) and leave at
any time; each keeps its slot, which is its id on the page and in ``trajectory.csv``. With a
:class:`~fwflock.config.LinkConfig`, each follower observes through the radio links of
:mod:`fwflock.safety.links` (delay, loss, position noise) instead of the truth.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fwflock.config import ConfigError, GcsConfig, HighFiConfig, LinkConfig, ScenarioConfig, ShieldConfig, SimConfig
from fwflock.eval.follower import decide_each, follower_actor
from fwflock.eval.rollout import CSV_HEADER, Flight, csv_step
from fwflock.eval.squad import flight_summary
from fwflock.gcs.record import Recorder
from fwflock.mdp.observation import observe
from fwflock.mdp.reward import compute_reward
from fwflock.safety.links import Links
from fwflock.safety.shield import Shield, relative_drift
from fwflock.sim.flock import spawn_followers
from fwflock.sim.kinematics import PSI, STATE_DIM, FixedWingKinematics, action_bounds, action_to_setpoint

CONTROLLERS = ("semp", "cnnmp", "lstm", "sa", "rule")
"""Follower controllers the page can switch between: the shipped policies and the rule controller."""


class KinematicSquad:
    """Eq. (1) for the leader and every follower slot; empty slots stand still."""

    def __init__(self, sim: SimConfig, slots: int, generator: torch.Generator) -> None:
        self.kinematics = FixedWingKinematics(sim)
        self.generator = generator
        self.state = torch.zeros(1 + slots, STATE_DIM)
        sigma = torch.tensor([sim.noise_xy, sim.noise_xy, sim.noise_psi]).expand(1 + slots, 3).clone()
        if not sim.leader_noise:
            sigma[0] = 0.0
        self.sigma = sigma  # eq. (1)'s eta_x, eta_y, eta_psi, held over a step

    def place(self, slot: int, state: torch.Tensor) -> None:
        self.state[slot] = state

    def remove(self, slot: int) -> None:
        pass  # the slot's last state stays; it is masked out everywhere

    def advance(self, setpoints: torch.Tensor, present: torch.Tensor) -> None:
        eta = torch.randn(self.state.shape[0], 3, generator=self.generator) * self.sigma
        new = self.kinematics.step(self.state, setpoints, eta)
        self.state = torch.where(present[:, None], new, self.state).contiguous()

    def states(self) -> torch.Tensor:
        return self.state.clone()

    def drift(self) -> torch.Tensor:
        """``[1+slots, 2]`` the wind each UAV flies in: none here (the paper's calm model)."""
        return torch.zeros(self.state.shape[0], 2)


class JSBSimSquad:
    """An X8 in JSBSim with its autopilot per present slot (:class:`~fwflock.highfi.uav.X8`)."""

    def __init__(self, sim: SimConfig, slots: int, highfi: HighFiConfig, seed: int) -> None:
        from fwflock.highfi.uav import LocalFrame

        self.sim, self.highfi, self.seed = sim, highfi, seed
        self.frame = LocalFrame()
        self.uavs: list[Any] = [None] * (1 + slots)
        self.state = torch.zeros(1 + slots, STATE_DIM)
        self.spawned = 0
        self.noise = np.random.default_rng([seed, 33])  # the drift estimates' noise, as fly_highfi draws it

    def place(self, slot: int, state: torch.Tensor) -> None:
        from fwflock.highfi.uav import X8

        h = self.highfi
        x, y, psi, _, v, _ = (float(s) for s in state)
        self.spawned += 1
        self.uavs[slot] = X8(
            self.frame, x, y, psi, v, h.altitude, h.jsbsim_rate, h.wind_speed, h.wind_from, h.turbulence,
            seed=self.seed * 101 + self.spawned, wind_ramp=h.wind_ramp,
        )  # fmt: skip
        self._read(slot)

    def remove(self, slot: int) -> None:
        self.uavs[slot] = None

    def _read(self, slot: int) -> None:
        self.state[slot, :5] = torch.tensor(self.uavs[slot].state())

    def advance(self, setpoints: torch.Tensor, present: torch.Tensor) -> None:
        for i, u in enumerate(self.uavs):
            if u is not None:
                u.set_setpoints(float(setpoints[i, 0]), float(setpoints[i, 1]))
        for i, u in enumerate(self.uavs):
            if u is not None:
                u.run(self.sim.dt)
                self._read(i)

    def states(self) -> torch.Tensor:
        return self.state.clone()

    def drift(self) -> torch.Tensor:
        """``[1+slots, 2]`` each present X8's drift as its autopilot reports it, with
        ``HighFiConfig.drift_noise`` (the shield's ground tracks); 0 for empty slots."""
        out = self.noise.normal(0.0, self.highfi.drift_noise, (len(self.uavs), 2))
        for i, u in enumerate(self.uavs):
            out[i] = (0.0, 0.0) if u is None else np.add(u.drift(), out[i])
        return torch.tensor(out, dtype=torch.float32)


class LiveFlight:
    """One flight flown step by step: the operator's leader, a controller on every follower.

    Args:
        checkpoint: the followers' controller: a shipped policy's name, a policy file, or ``rule``.
        cfg: the station's settings (squad size limits, backend).
        highfi: wind, turbulence, altitude and rate of the JSBSim backend.
        seed: seeds the disturbances and the spawn positions; a reset starts from the same seed.
        shield: the separation shield between the controller and the followers (None: off).
        links: the radio links the followers observe through (None or perfect: the truth); seeded
            with ``seed``.
        record: a folder to append every flight to as it flies (:class:`~fwflock.gcs.record.Recorder`;
            None: kept in memory only).

    Thread safety: one thread at a time may fly, command or reset the flight; :meth:`flight`,
    :meth:`summary` and :meth:`csv_chunks` may run in any other thread at the same time. They read a
    snapshot of the record taken under :attr:`lock`.
    """

    clock_fixed: str | None = None
    """Why the page may not pause or change the time factor (None: it may)."""

    def __init__(
        self,
        checkpoint: str = "semp",
        cfg: GcsConfig | None = None,
        highfi: HighFiConfig | None = None,
        seed: int = 0,
        shield: ShieldConfig | None = None,
        links: LinkConfig | None = None,
        record: str | Path | None = None,
    ) -> None:
        self.cfg, self.highfi, self.seed = cfg or GcsConfig(), highfi or HighFiConfig(), seed
        self.lock = threading.Lock()
        self.shield_cfg = shield
        self.link_cfg = links if links is not None and not links.perfect else None
        self.set_controller(checkpoint)  # a bad controller fails before the recording folder is made
        self.recorder = Recorder(record) if record is not None else None
        self.world = self.policy_sim  # the dynamics the squad flies: the first controller's SimConfig
        self.scenario = dataclasses.replace(ScenarioConfig(), max_followers=self.cfg.max_followers)
        self.reset()

    # --- controller and squad ------------------------------------------------------------------
    def set_controller(self, checkpoint: str) -> None:
        """Hand the followers to another controller, effective from the next step."""
        self.actor, self.policy_sim, self.reward_cfg, self.controller = follower_actor(checkpoint)
        self.checkpoint = str(checkpoint)
        self.high = torch.tensor(action_bounds(self.policy_sim))
        self.shield = Shield.build(self.policy_sim, self.shield_cfg) if self.shield_cfg is not None else None

    def reset(self) -> None:
        """Start over: the leader at the origin heading east, wings level at mid airspeed, and
        ``cfg.followers`` followers spawned around it. The recorder ends the flight before and
        starts a new one."""
        if hasattr(self, "_states"):
            self.finish()
        n = self.cfg.max_followers
        self.generator = torch.Generator().manual_seed(self.seed)
        if self.cfg.backend == "jsbsim":
            self.squad: KinematicSquad | JSBSimSquad = JSBSimSquad(self.world, n, self.highfi, self.seed)
        else:
            self.squad = KinematicSquad(self.world, n, self.generator)
        v0 = 0.5 * (self.world.v_min + self.world.v_max)
        self.squad.place(0, torch.tensor([0.0, 0.0, 0.0, 0.0, v0, 0.0]))
        self.active = torch.zeros(n, dtype=torch.bool)
        self.joined_order: list[int] = []
        self.command = torch.tensor([0.0, v0])  # the operator's (phi_d [rad], v_d [m/s])
        self.flown = self.command.clone()
        self._begin_record(self.squad.states())
        self.shielded: list[int] = []  # the followers the shield overrode in the last step
        self.shield_steps = 0
        self.follower_steps = 0
        self.radio = Links(self.link_cfg, seed=self.seed) if self.link_cfg is not None else None
        self.flown_sp = self.squad.states()[:, [3, 4]].clone()  # what the links' intents carry
        for _ in range(self.cfg.followers):
            self.join()

    def _begin_record(self, now: torch.Tensor) -> None:
        """Start the record (and the recorder's new flight) at step 0 from ``now [1+N, 6]`` and :attr:`active`."""
        self.t = 0
        self.step_s: list[float] = []
        with self.lock:
            self._states, self._active = [now[:, :5].numpy()], [self.active.numpy().copy()]
            self._reward: list[np.ndarray] = []
            self._collided: list[np.ndarray] = []
            self._text: list[str] = []  # the CSV rows of every recorded step but the last (which may change)
            self._first = 0  # the step number of _states[0]
        if self.recorder is not None:
            self.recorder.start()

    def finish(self) -> None:
        """End the recorded flight on disk: its last step, then ``summary.json`` (no-op without a recorder)."""
        if self.recorder is not None:
            with self.lock:
                last = csv_step(self._first + len(self._states) - 1, self._states[-1], self._active[-1])
            self.recorder.finish(last, self.summary())

    @property
    def n_followers(self) -> int:
        return int(self.active.sum())

    def join(self) -> int:
        """Spawn a follower in the first free slot; returns its id. Refused beyond ``max_followers``."""
        free = (~self.active).nonzero().flatten()
        if free.numel() == 0:
            raise ConfigError(f"the squad is full: at most {self.cfg.max_followers} followers")
        slot = int(free[0])
        now = self.squad.states()
        which = torch.zeros(1, self.cfg.max_followers, dtype=torch.bool)
        which[0, slot] = True
        placed = spawn_followers(now[None, 0], now[None, 1:], self.active[None], which, self.scenario, self.generator)
        self.squad.place(1 + slot, placed[0, slot])
        self.active[slot] = True
        self.joined_order.append(slot)
        self._amend_last_row()
        return slot

    def leave(self, slot: int | None = None) -> int:
        """Take follower ``slot`` out of the squad (default: the one that joined last); returns its id."""
        if slot is None:
            if not self.joined_order:
                raise ConfigError("there is no follower to remove")
            slot = self.joined_order[-1]
        if not (0 <= slot < self.cfg.max_followers) or not bool(self.active[slot]):
            raise ConfigError(f"id: no follower {slot} in the squad (ids: {self.ids()})")
        self.active[slot] = False
        self.joined_order.remove(slot)
        self.squad.remove(1 + slot)
        self._amend_last_row()
        return slot

    def ids(self) -> list[int]:
        return self.active.nonzero().flatten().tolist()

    def _amend_last_row(self) -> None:
        """A join or leave between steps shows in the state recorded at the current step."""
        states, active = self.squad.states()[:, :5].numpy(), self.active.numpy().copy()
        with self.lock:
            self._states[-1], self._active[-1] = states, active

    def set_command(self, roll: float | None = None, airspeed: float | None = None) -> None:
        """The operator's roll [rad] and airspeed [m/s] setpoints for the leader, from the next step."""
        w = self.world
        if roll is not None:
            if not (math.isfinite(roll) and abs(roll) <= w.roll_bound + 1e-9):
                raise ConfigError(f"roll must be within +-{math.degrees(w.roll_bound):g} deg (got {roll!r} rad)")
            self.command[0] = max(-w.roll_bound, min(w.roll_bound, roll))
        if airspeed is not None:
            if not (math.isfinite(airspeed) and w.v_min <= airspeed <= w.v_max):
                raise ConfigError(f"airspeed must be in [{w.v_min:g}, {w.v_max:g}] m/s (got {airspeed!r})")
            self.command[1] = airspeed

    # --- one decision step ---------------------------------------------------------------------
    def step(self) -> None:
        """Fly one decision step: each follower decides from its own view, then the backend flies."""
        t0 = time.perf_counter()
        now = self.squad.states()
        # s_6^e, s_9^e (eq. 2): the setpoint the operator just gave, or the one flown in the last step,
        # as the controller was trained (SimConfig.leader_setpoint_obs).
        shown = self.command if self.policy_sim.leader_setpoint_obs == "coming" else self.flown
        age = None
        if self.radio is None:
            obs = observe(now[None, 0], shown[None], now[None, 1:], self.active[None])
        else:  # what each follower received instead of the truth
            obs = self.radio.observe_squad(now, shown, self.active, self.world, self.flown_sp)
            age = self.radio.others_age()
        setpoints = now[:, [3, 4]].clone()
        setpoints[0] = self.command
        acts = decide_each(self.actor, obs, self.high)  # decentralized: one follower at a time
        self.shielded = []
        if self.shield is not None:  # each row uses only that follower's own observation
            drift = None
            if self.shield.cfg.ground:  # each follower's drift, as fly_highfi reads it only for ground tracks
                drift = relative_drift(self.squad.drift()[None, 1:], now[None, 1:, PSI])
            acts, over = self.shield(obs, acts, age, drift)
            self.shielded = over[0].nonzero().flatten().tolist()
            self.shield_steps += len(self.shielded)
        self.follower_steps += self.n_followers
        for i in self.ids():
            setpoints[1 + i] = action_to_setpoint(now[1 + i], acts[0, i], self.policy_sim)
        present = torch.cat((torch.ones(1, dtype=torch.bool), self.active))
        self.squad.advance(setpoints, present)
        self.flown_sp = setpoints
        self.flown = self.command.clone()
        self._end_step(self.squad.states(), t0)

    def _end_step(self, new: torch.Tensor, t0: float) -> None:
        """Record the states ``new [1+N, 6]`` after a step, scored with eqs. (6)-(8), and the step's wall
        time since ``t0`` (``time.perf_counter()``)."""
        r = compute_reward(observe(new[None, 0], self.command[None], new[None, 1:], self.active[None]), self.reward_cfg)
        self.t += 1
        self._record(new, r.total[0].numpy(), r.collided[0].numpy())
        self.step_s.append(time.perf_counter() - t0)
        del self.step_s[:-200]

    def _record(self, new: torch.Tensor, reward: np.ndarray, collided: np.ndarray) -> None:
        done = csv_step(self.t - 1, self._states[-1], self._active[-1])  # the step before is final now
        if self.recorder is not None:
            self.recorder.write(done)
        with self.lock:
            self._text.append(done)
            self._states.append(new[:, :5].numpy())
            self._active.append(self.active.numpy().copy())
            self._reward.append(np.where(self._active[-2], reward, 0.0))
            self._collided.append(collided & self._active[-2])
            extra = len(self._reward) - self.cfg.record_steps
            if extra > 0:  # keep the newest record_steps steps
                del self._states[:extra], self._active[:extra], self._reward[:extra], self._collided[:extra]
                del self._text[:extra]
                self._first += extra

    def _snapshot(self) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        with self.lock:
            return list(self._states), list(self._active), list(self._reward), list(self._collided)

    # --- what the page and the download see ------------------------------------------------------
    def links_text(self) -> str | None:
        """The page's one-line description of imperfect radio links, or None when they are perfect."""
        links = self.link_cfg
        if links is None:
            return None
        noise = f", noise {links.position_noise:g} m" if links.position_noise > 0 else ""
        commands = ", commands to every follower" if links.commands else ""
        return f"links: delay {links.delay} step(s), loss {100 * links.loss:g} %{noise}{commands}"

    def positions(self) -> np.ndarray:
        """``[1+N, 5]`` (x, y, psi, phi, v) now."""
        return self._states[-1]

    def flight(self) -> Flight:
        """The recorded flight since the last reset (the newest ``record_steps`` steps)."""
        states, active, reward, collided = self._snapshot()
        return Flight(
            states=np.stack(states),
            active=np.stack(active),
            reward=np.stack(reward) if reward else np.zeros((0, self.cfg.max_followers)),
            collided=np.stack(collided) if collided else np.zeros((0, self.cfg.max_followers), bool),
        )

    def csv_chunks(self, steps_per_chunk: int = 500) -> Iterator[str]:
        """``trajectory.csv`` of :meth:`flight` in chunks of ``steps_per_chunk`` steps. Each step's rows
        are formatted once, when the step is final. The bytes are ``flight().write_csv``'s, except that
        past ``record_steps`` the steps keep their numbers since the reset."""
        with self.lock:
            text = list(self._text)
            last = csv_step(self._first + len(self._states) - 1, self._states[-1], self._active[-1])
        yield CSV_HEADER
        for i in range(0, len(text), steps_per_chunk):
            yield "".join(text[i : i + steps_per_chunk])
        yield last

    def summary(self) -> dict[str, Any]:
        """``summary.json``: the squad test's summary of the recorded flight, and what flew it (JSON-safe:
        non-finite numbers are None)."""
        return _plain({
            "controller": self.controller,
            "checkpoint": self.checkpoint,
            "backend": self.cfg.backend,
            "seed": self.seed,
            "time_s": self.t * self.world.dt,
            "highfi": dataclasses.asdict(self.highfi) if self.cfg.backend == "jsbsim" else None,
            "shield": dataclasses.asdict(self.shield_cfg) if self.shield_cfg is not None else None,
            "shield_rate": self.shield_steps / max(1, self.follower_steps),
            "links": dataclasses.asdict(self.link_cfg) if self.link_cfg is not None else None,
            **flight_summary(self.flight(), self.reward_cfg),
        })  # fmt: skip


def _plain(x: Any) -> Any:
    """JSON-safe: non-finite floats become None, numpy scalars Python numbers."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


__all__ = ["CONTROLLERS", "JSBSimSquad", "KinematicSquad", "LiveFlight"]
