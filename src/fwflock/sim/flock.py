"""B independent flocks, each with one leader and up to N follower slots, stepped in lockstep.

Tensors (batch first):

- ``state``     ``[B, 1+N, 6]``  UAV states; index 0 is the leader, 1..N the follower slots.
- ``setpoint``  ``[B, 1+N, 2]``  setpoints (phi_d, v_d) flown during the last decision step.
- ``leader_command`` ``[B, 2]``  the leader setpoints the followers observe (s_6^e, s_9^e):
  the coming step's, or the step's just flown (``SimConfig.leader_setpoint_obs``).
- ``active``    ``[B, N]`` bool  which follower slots are in the squad now.
- ``join_step`` / ``leave_step`` ``[B, N]`` long: a slot is active while
  ``join_step <= t < leave_step``; :data:`NEVER` means "not scheduled".
- ``t``         ``[B]`` long     decision steps since the flock's reset.

Followers that join mid-episode are spawned at the moment they join, from the same distribution
as the initial followers (:func:`spawn_followers`), so a flock of different n can share a batch
with flocks of any other n.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from fwflock.compiling import compile_static
from fwflock.config import DYNAMICS_FIELDS, ConfigError, ScenarioConfig, SimConfig
from fwflock.sim.kinematics import (
    PHI,
    PSI,
    STATE_DIM,
    FixedWingKinematics,
    V,
    X,
    Y,
    action_to_setpoint,
    batch_fastest,
)
from fwflock.sim.leaders import Leader, make_leader

NEVER = 2**62  # a step no episode reaches: "never joins" / "never leaves"


class Membership(NamedTuple):
    """Squad changes made by one :meth:`Flock.step`, each ``[B, N]`` bool."""

    acted: Tensor
    """Slots that were active during the step (they chose the actions that were applied)."""
    joined: Tensor
    """Slots that became active at the end of the step (freshly spawned)."""
    left: Tensor
    """Slots that stopped being active at the end of the step."""


def spawn_followers(
    leader: Tensor,
    followers: Tensor,
    placed: Tensor,
    which: Tensor,
    cfg: ScenarioConfig,
    generator: torch.Generator,
) -> Tensor:
    """Draw initial states for the follower slots in ``which``, around the leader.

    The distribution (ours; the paper only says "initialized randomly"): distance to the leader
    uniform in [init_radius_min, init_radius_max], bearing uniform on the circle, heading within
    +-init_heading_spread of the leader's, wings level, airspeed uniform in
    [init_speed_min, init_speed_max]. Each new follower tries ``spawn_candidates`` positions and
    takes the first at least ``init_min_separation`` from every follower already placed, or the
    farthest one when none is.

    Args:
        leader: ``[B, 6]`` leader states.
        followers: ``[B, N, 6]`` current follower states.
        placed: ``[B, N]`` bool, followers already in the sky that new ones must keep clear of.
        which: ``[B, N]`` bool, slots to spawn.
        cfg: scenario config.
        generator: the flock's random generator.

    Returns:
        ``[B, N, 6]`` follower states with the ``which`` slots replaced.
    """
    b, n, _ = followers.shape
    dev, dt = followers.device, followers.dtype
    k = cfg.spawn_candidates
    out = followers.clone()
    placed = placed.clone()
    pos = out[..., X : Y + 1]  # [B, N, 2] view of out
    # Slots are placed one after another because each must keep clear of those placed before it;
    # the loop runs over at most N slots at reset or join time, never in the per-step hot path.
    for i in range(n):
        u = torch.rand(b, k, 2, generator=generator, device=dev, dtype=dt)
        r = cfg.init_radius_min + (cfg.init_radius_max - cfg.init_radius_min) * u[..., 0]
        bearing = (2.0 * u[..., 1] - 1.0) * math.pi
        cand = leader[:, None, X : Y + 1] + torch.stack((r * torch.cos(bearing), r * torch.sin(bearing)), -1)
        gap = torch.linalg.vector_norm(cand[:, :, None, :] - pos[:, None, :, :], dim=-1)  # [B, K, N]
        gap = gap.masked_fill(~placed[:, None, :], math.inf).amin(-1)  # [B, K]
        ok = gap >= cfg.init_min_separation
        first_ok = torch.where(ok.any(-1), ok.to(torch.int8).argmax(-1), gap.argmax(-1))  # [B]
        chosen = cand[torch.arange(b, device=dev), first_ok]  # [B, 2]
        extra = torch.rand(b, 2, generator=generator, device=dev, dtype=dt)
        new = torch.zeros(b, STATE_DIM, device=dev, dtype=dt)
        new[:, X : Y + 1] = chosen
        new[:, PSI] = leader[:, PSI] + (2.0 * extra[:, 0] - 1.0) * cfg.init_heading_spread
        new[:, PSI] = torch.remainder(new[:, PSI] + math.pi, 2 * math.pi) - math.pi
        new[:, V] = cfg.init_speed_min + (cfg.init_speed_max - cfg.init_speed_min) * extra[:, 1]
        out[:, i] = torch.where(which[:, i, None], new, out[:, i])
        placed[:, i] |= which[:, i]
    return out


class Flock:
    """The batched flock simulator: kinematics, leader, and squad membership. No MDP here.

    Args:
        batch_size: B, the number of independent flocks.
        sim: kinematics config.
        scenario: squad size, initial states, leader name.
        leader: a :class:`Leader` instance; default ``make_leader(scenario.leader)``.
        device: torch device for every tensor.
        seed: seed of the flock's own generator; None draws one from the OS.
        compile: ``torch.compile`` eqs. (4)-(5) and the RK4 step (faster; costs a one-off compile).
    """

    def __init__(
        self,
        batch_size: int,
        sim: SimConfig | None = None,
        scenario: ScenarioConfig | None = None,
        leader: Leader | None = None,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        compile: bool = False,
    ) -> None:
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ConfigError(f"batch_size must be an integer >= 1 (got {batch_size!r})")
        self.sim_cfg = sim or SimConfig()
        self.scenario_cfg = scenario or ScenarioConfig()
        self.batch_size = batch_size
        self.n_slots = self.scenario_cfg.max_followers
        self.device = torch.device(device)
        self.dtype = getattr(torch, self.sim_cfg.dtype)
        self.generator = torch.Generator(device=self.device)
        self.seed(seed)
        self.kinematics = FixedWingKinematics(self.sim_cfg)
        if leader is None:
            leader = make_leader(self.scenario_cfg.leader, self.scenario_cfg, self.sim_cfg)
        self.leader = leader
        self.preview = self.sim_cfg.leader_setpoint_obs == "coming"
        self._advance = compile_static(self._advance_impl) if compile else self._advance_impl
        self.action_high = torch.tensor(
            [self.sim_cfg.max_roll_action, self.sim_cfg.max_speed_action], device=self.device, dtype=self.dtype
        )
        sigma = [self.sim_cfg.noise_xy, self.sim_cfg.noise_xy, self.sim_cfg.noise_psi]
        self._sigma = torch.tensor(sigma, device=self.device, dtype=self.dtype)
        self._sigma = self._sigma.expand(1 + self.n_slots, 3).clone()  # [1+N, 3]
        if not self.sim_cfg.leader_noise:
            self._sigma[0] = 0.0
        b, n = batch_size, self.n_slots
        self.state = torch.zeros(b, 1 + n, STATE_DIM, device=self.device, dtype=self.dtype)
        self.setpoint = torch.zeros(b, 1 + n, 2, device=self.device, dtype=self.dtype)
        self.leader_command = torch.zeros(b, 2, device=self.device, dtype=self.dtype)
        self.t = torch.zeros(b, dtype=torch.long, device=self.device)
        self.join_step = torch.full((b, n), NEVER, dtype=torch.long, device=self.device)
        self.leave_step = torch.full((b, n), NEVER, dtype=torch.long, device=self.device)
        self.active = torch.zeros(b, n, dtype=torch.bool, device=self.device)
        self.windy = self.scenario_cfg.wind_max > 0 or self.scenario_cfg.gust_sigma > 0
        self.wind = torch.zeros(b, 2, device=self.device, dtype=self.dtype)
        """``[B, 2]`` each flock's steady wind (east, north) [m/s] for this episode (ScenarioConfig.wind_max)."""
        self.gust = torch.zeros(b, 1 + n, 2, device=self.device, dtype=self.dtype)
        """``[B, 1+N, 2]`` each UAV's gust (east, north) [m/s] of the coming step (ScenarioConfig.gust_sigma)."""
        self.flown_wind = torch.zeros(b, 1 + n, 2, device=self.device, dtype=self.dtype)
        """``[B, 1+N, 2]`` the wind (steady plus gust) each UAV flew in over the last step [m/s]: its
        drift, as an autopilot would estimate it (the separation shield's ground tracks)."""
        self.dyn = self._nominal_dynamics() if self.scenario_cfg.dynamics_randomization else None
        """``[B, 1, 4]`` each flock's model parameters for this episode (tau_roll, tau_speed,
        tau_speed_down, turn_rate_factor) under ``dynamics_randomization``; None: SimConfig's."""

    # --- views -------------------------------------------------------------------------------
    @property
    def leader_state(self) -> Tensor:
        """``[B, 6]`` leader states."""
        return self.state[:, 0]

    @property
    def follower_state(self) -> Tensor:
        """``[B, N, 6]`` follower states (inactive slots hold stale but finite values)."""
        return self.state[:, 1:]

    @property
    def leader_setpoint(self) -> Tensor:
        """``[B, 2]`` the setpoints (phi_d^l, v_d^l) the leader flew during the last decision step."""
        return self.setpoint[:, 0]

    @property
    def n_active(self) -> Tensor:
        """``[B]`` number of active followers per flock."""
        return self.active.sum(-1)

    def seed(self, seed: int | None) -> None:
        """Reseed the flock's generator (None: from the OS)."""
        if seed is None:
            self.generator.seed()
            return
        from fwflock.checks import check_seed

        self.generator.manual_seed(check_seed(seed))

    # --- episode control ---------------------------------------------------------------------
    def _membership(self) -> Tensor:
        return membership(self.t, self.join_step, self.leave_step)

    def reset(
        self,
        mask: Tensor | None = None,
        n_followers: int | Tensor | None = None,
        join_step: Tensor | None = None,
        leave_step: Tensor | None = None,
    ) -> None:
        """Start new episodes in the flocks selected by ``mask`` (``[B]`` bool; None: all).

        Args:
            mask: which flocks to reset.
            n_followers: followers active from step 0, an int or ``[B]``; None draws n uniformly
                from [min_followers, max_followers] per flock (Sec. IV-A). Ignored when
                ``join_step`` is given.
            join_step: ``[B, N]`` or ``[N]`` step at which each slot joins (NEVER: unused slot).
            leave_step: ``[B, N]`` or ``[N]`` step at which each slot leaves (default NEVER).
        """
        b, n, dev = self.batch_size, self.n_slots, self.device
        sc = self.scenario_cfg
        mask = torch.ones(b, dtype=torch.bool, device=dev) if mask is None else mask.to(dev, torch.bool)
        if join_step is None:
            if n_followers is None:
                lo, hi = sc.min_followers, sc.max_followers
                nf = torch.randint(lo, hi + 1, (b,), generator=self.generator, device=dev)
            else:
                nf = torch.as_tensor(n_followers, device=dev).expand(b)
                if bool(((nf < 1) | (nf > n)).any()):
                    raise ConfigError(f"n_followers must be in [1, {n}] (max_followers) (got {nf.tolist()})")
            slots = torch.arange(n, device=dev)
            join = torch.where(slots < nf[:, None], 0, NEVER)
        else:
            join = torch.as_tensor(join_step, dtype=torch.long, device=dev).expand(b, n)
            if bool((join < 0).any()):
                raise ConfigError("join_step must be >= 0 for every slot")
        leave = torch.full((b, n), NEVER, dtype=torch.long, device=dev)
        if leave_step is not None:
            leave = torch.as_tensor(leave_step, dtype=torch.long, device=dev).expand(b, n)
            if bool(((leave <= join) & (join < NEVER)).any()):
                raise ConfigError("leave_step must be > join_step for every used slot")
        m2 = mask[:, None]
        self.join_step = torch.where(m2, join, self.join_step)
        self.leave_step = torch.where(m2, leave, self.leave_step)
        self.t = torch.where(mask, 0, self.t)

        # Leader: at the origin, random heading, wings level, random airspeed (ours).
        u = torch.rand(b, 2, generator=self.generator, device=dev, dtype=self.dtype)
        lead = torch.zeros(b, STATE_DIM, device=dev, dtype=self.dtype)
        lead[:, PSI] = (2.0 * u[:, 0] - 1.0) * math.pi
        lead[:, V] = sc.init_speed_min + (sc.init_speed_max - sc.init_speed_min) * u[:, 1]
        fol = spawn_followers(
            lead,
            self.follower_state,
            torch.zeros(b, n, dtype=torch.bool, device=dev),
            torch.ones(b, n, dtype=torch.bool, device=dev),
            sc,
            self.generator,
        )
        new_state = torch.cat((lead[:, None], fol), dim=1)
        new_sp = new_state[..., [PHI, V]]  # hold the current roll and airspeed until told otherwise
        self.state = batch_fastest(torch.where(mask[:, None, None], new_state, self.state))
        self.setpoint = batch_fastest(torch.where(mask[:, None, None], new_sp, self.setpoint))
        self.active = self._membership()
        self.leader.reset(self, mask)
        self._next_command(mask)
        if self.dyn is not None:
            self.dyn = torch.where(mask[:, None, None], self._draw_dynamics(), self.dyn)
        if self.windy:  # only then: the paper's model draws the same numbers as before wind existed
            self._draw_wind(mask)

    def _draw_wind(self, mask: Tensor) -> None:
        """A new steady wind per flock in ``mask`` and its gusts from their stationary distribution."""
        sc, b, dev = self.scenario_cfg, self.batch_size, self.device
        u = torch.rand(b, 2, generator=self.generator, device=dev, dtype=self.dtype)
        speed, heading = sc.wind_max * u[:, 0], 2 * math.pi * u[:, 1]  # heading: where it blows to
        wind = torch.stack((speed * torch.cos(heading), speed * torch.sin(heading)), dim=-1)
        self.wind = torch.where(mask[:, None], wind, self.wind)
        g = torch.randn(self.gust.shape, generator=self.generator, device=dev, dtype=self.dtype) * sc.gust_sigma
        self.gust = torch.where(mask[:, None, None], g, self.gust)
        self.flown_wind = torch.where(mask[:, None, None], self.wind[:, None, :] + g, self.flown_wind)

    def set_wind(self, wind: Tensor) -> None:
        """Set every flock's steady wind ``[B, 2]`` or ``[2]`` (east, north) [m/s] by hand, e.g. to test
        a known wind; the episode keeps it until the next reset draws one (with ``wind_max > 0``)."""
        self.wind = torch.as_tensor(wind, device=self.device, dtype=self.dtype).expand(self.batch_size, 2).clone()
        self.windy = True

    def _wind_step(self) -> Tensor:
        """``[B, 1+N, 2]`` the wind each UAV flies in over the coming step: the steady wind plus its
        gust, which then moves on as an Ornstein-Uhlenbeck process (exact discretization over dt)."""
        sc = self.scenario_cfg
        out = self.wind[:, None, :] + self.gust
        self.flown_wind = out
        if sc.gust_sigma > 0:
            a = math.exp(-self.sim_cfg.dt / sc.gust_tau)
            noise = torch.randn(self.gust.shape, generator=self.generator, device=self.device, dtype=self.dtype)
            self.gust = a * self.gust + sc.gust_sigma * math.sqrt(1 - a * a) * noise
        return out

    def _nominal_dynamics(self) -> Tensor:
        c = self.sim_cfg
        row = [c.tau_roll, c.tau_speed, c.tau_slowing, c.turn_rate_factor]
        return torch.tensor(row, device=self.device, dtype=self.dtype).expand(self.batch_size, 1, 4).clone()

    def _draw_dynamics(self) -> Tensor:
        """``[B, 1, 4]`` model parameters drawn uniformly from ``dynamics_randomization``, one set
        per flock (its UAVs share it); fields not listed keep SimConfig's. A randomized tau_speed
        also sets the slowing-down lag unless that is drawn or set too."""
        dyn = self._nominal_dynamics()
        ranges = self.scenario_cfg.dynamics_randomization
        assert not isinstance(ranges, str), "ScenarioConfig.__post_init__ resolves 'x8' to its ranges"
        u = torch.rand(self.batch_size, len(ranges), generator=self.generator, device=self.device, dtype=self.dtype)
        col = {name: i for i, name in enumerate(DYNAMICS_FIELDS)}
        names = [name for name, _, _ in ranges]
        for j, (name, lo, hi) in enumerate(ranges):
            dyn[:, 0, col[name]] = lo + (hi - lo) * u[:, j]
        if "tau_speed" in names and "tau_speed_down" not in names and self.sim_cfg.tau_speed_down is None:
            dyn[:, 0, 2] = dyn[:, 0, 1]
        return dyn

    def _next_command(self, mask: Tensor | None = None) -> None:
        """Set :attr:`leader_command` for the flocks in ``mask`` (None: all), per ``leader_setpoint_obs``.

        With ``coming`` the leader chooses the next step's setpoints now, from the current state, and
        flies them in the next :meth:`step`; with ``flown`` the followers see the setpoints just flown.
        """
        cmd = self.leader.setpoints(self) if self.preview else self.setpoint[:, 0]
        self.leader_command = cmd.clone() if mask is None else torch.where(mask[:, None], cmd, self.leader_command)

    # --- dynamics ----------------------------------------------------------------------------
    def check_actions(self, actions: Tensor) -> Tensor:
        """Validate follower actions ``[B, N, 2]``.

        Entries of inactive slots are ignored (they may hold anything, NaN included). Actions
        outside the box are clipped in :meth:`step` (or rejected here with ``clip_actions=False``).

        Raises:
            ValueError: wrong shape, a non-finite action of an active follower, or (with
                ``clip_actions=False``) an action outside the box.
        """
        b, n = self.batch_size, self.n_slots
        if not isinstance(actions, torch.Tensor):
            try:  # a NumPy array or nested lists
                actions = torch.as_tensor(actions, dtype=self.dtype)
            except (TypeError, ValueError, RuntimeError):
                raise ValueError(
                    f"actions must be a [B, N, 2] = [{b}, {n}, 2] tensor or array of numbers "
                    f"(got {type(actions).__name__})"
                ) from None
        if tuple(actions.shape) != (b, n, 2):
            raise ValueError(f"actions must have shape [B, N, 2] = [{b}, {n}, 2] (got {list(actions.shape)})")
        actions = actions.to(self.device, self.dtype)
        if not bool(torch.isfinite(actions).all()):  # one reduction on the common path
            bad = ~torch.isfinite(actions).all(-1) & self.active
            if bool(bad.any()):
                fb, fi = (int(v) for v in bad.nonzero()[0])
                got = actions[fb, fi].tolist()
                raise ValueError(f"actions must be finite; flock {fb}, follower slot {fi} got {got}")
        if not self.sim_cfg.clip_actions:
            outside = (actions.abs() > self.action_high).any(-1) & self.active
            if bool(outside.any()):
                hi = self.action_high.tolist()
                raise ValueError(
                    f"actions must lie in [-{hi[0]:.4f}, {hi[0]:.4f}] x [-{hi[1]}, {hi[1]}] (clip_actions=False)"
                )
        return actions

    def _advance_impl(
        self,
        state: Tensor,
        setpoint: Tensor,
        actions: Tensor,
        active: Tensor,
        sp_leader: Tensor,
        eta: Tensor,
        dyn: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Eqs. (4)-(5) for the followers, then eq. (1) for every UAV. Pure: no randomness, no state."""
        act = active[..., None]
        a = torch.where(act, actions, 0.0)  # inactive slots may hold NaN
        a = torch.maximum(torch.minimum(a, self.action_high), -self.action_high)  # into the action box
        sp_f = torch.where(act, action_to_setpoint(state[:, 1:], a, self.sim_cfg), setpoint[:, 1:])  # [B, N, 2]
        sp = batch_fastest(torch.cat((sp_leader[:, None], sp_f), dim=1))  # [B, 1+N, 2]
        return self.kinematics.step(state, sp, eta, dyn), sp

    def draw(self) -> tuple[Tensor, Tensor]:
        """The coming decision step's leader setpoints ``[B, 2]`` and its noise eta.

        The setpoints are :attr:`leader_command` (chosen at the end of the last step) with
        ``leader_setpoint_obs='coming'``, or drawn from the leader now with ``flown``. eta is
        ``[B, 1+N, 3]`` (batch-fastest), drawn once per decision step. Drawing it apart from the
        physics (:meth:`_advance_impl`) lets a caller fuse the physics into a larger compiled step.
        """
        sp_l = self.leader_command if self.preview else self.leader.setpoints(self)  # [B, 2]
        b, m = self.state.shape[:2]
        eta = torch.randn(3, m, b, generator=self.generator, device=self.device, dtype=self.dtype)
        eta = eta.permute(2, 1, 0) * self._sigma
        if self.windy:  # eq. (1) rows 1-2 with wind: ground velocity = v (cos psi, sin psi) + wind + eta
            eta = batch_fastest(torch.cat((eta[..., :2] + self._wind_step(), eta[..., 2:]), dim=-1))
        return sp_l, eta

    def commit(self, state: Tensor, setpoint: Tensor, t: Tensor, active: Tensor, joined_any: bool) -> Membership:
        """Install the state after a step's physics and squad ``active``, spawning the followers that
        joined, then set the leader command the followers observe next (:meth:`_next_command`).

        ``joined_any`` says whether any slot joined (``active & ~self.active`` anywhere): the caller
        knows it without another device sync when it computed the step in one graph.
        """
        acted = self.active
        self.state, self.setpoint, self.t, self.active = state, setpoint, t, active
        joined = active & ~acted
        if joined_any:
            fol = spawn_followers(
                self.leader_state, self.follower_state, acted & active, joined, self.scenario_cfg, self.generator
            )
            self.state = batch_fastest(torch.cat((self.state[:, :1], fol), dim=1))
            self.setpoint[:, 1:] = torch.where(joined[..., None], fol[..., [PHI, V]], self.setpoint[:, 1:])
        self._next_command()
        return Membership(acted=acted, joined=joined, left=acted & ~active)

    def step(self, actions: Tensor) -> Membership:
        """Apply follower actions (eqs. 4-5), fly one decision step (eq. 1), update the squad.

        Args:
            actions: ``[B, N, 2]`` follower actions (a_r, a_v); inactive slots are ignored.

        Returns:
            The squad changes made at the end of the step.
        """
        actions = self.check_actions(actions)
        sp_l, eta = self.draw()
        state, setpoint = self._advance(self.state, self.setpoint, actions, self.active, sp_l, eta, self.dyn)
        t = self.t + 1
        active = membership(t, self.join_step, self.leave_step)
        return self.commit(state, setpoint, t, active, bool((active & ~self.active).any()))


def membership(t: Tensor, join_step: Tensor, leave_step: Tensor) -> Tensor:
    """``[B, N]`` bool: the slots in the squad at step ``t [B]`` (``join_step <= t < leave_step``)."""
    return batch_fastest((t[:, None] >= join_step) & (t[:, None] < leave_step))
