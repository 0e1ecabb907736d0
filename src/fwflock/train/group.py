"""The runs of one embedding, trained in lockstep: stacked networks, one batched env, replay."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from fwflock.compiling import compile_static
from fwflock.config import ConfigError
from fwflock.mdp.env import FlockEnv
from fwflock.mdp.reward import Reward
from fwflock.nets import Actor, Critic
from fwflock.safety.links import Links
from fwflock.train.cacer import Learner
from fwflock.train.fused import FusedLearner
from fwflock.train.replay import ReplayBuffer
from fwflock.train.settings import Settings, TrainingError, env_seed, run_name


class Group:
    """The runs of one embedding: stacked networks, a batched env (one flock per run), replay."""

    def __init__(self, embedding: str, seeds: list[int], st: Settings, warm: bool = True) -> None:
        self.embedding, self.seeds, self.size = embedding, seeds, len(seeds)
        dev = torch.device(st.device)
        cfg = st.train
        scenario = dataclasses.replace(st.scenario, max_steps=cfg.steps)
        self.env = FlockEnv(
            self.size, st.sim, scenario, st.reward, device=dev, seed=env_seed(seeds), compile=cfg.compile
        )
        net_cfg = dataclasses.replace(st.net, embedding=embedding)
        actors, critics = [], []
        for s in seeds:  # one network pair per run, each initialised from its own seed
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(s)
                actors.append(Actor(net_cfg, st.sim, st.reward).to(dev))
                critics.append(Critic(net_cfg, st.sim, st.reward).to(dev))
            if st.init and warm:
                _warm_start(actors[-1], critics[-1], Path(st.init) / run_name(embedding, s))
        self.templates = (actors[0], critics[0])
        self.learner = (FusedLearner if cfg.compile else Learner)(
            actors, critics, cfg.lr_actor, cfg.lr_critic, cfg.gamma, reward_scale=cfg.reward_scale
        )
        self.replay = ReplayBuffer(self.size, cfg.buffer_size, self.env.n_slots - 1, device=dev, compile=cfg.compile)
        self.gens = [torch.Generator(device=dev).manual_seed(s + 7_777_777) for s in seeds]
        self.high = self.env.flock.action_high
        # explore_clip scales sigma by each action's half-range; in absolute units, sigma per action
        # is divided by it first (once per change of sigma, not per step).
        self._sigma_unit = 1.0 / self.high if cfg.sigma_units == "absolute" else torch.ones_like(self.high)
        self.learning_starts = cfg.learning_starts
        self.near = (cfg.near_penalty, cfg.near_distance)
        # Imperfect links: every follower learns from what it received (s and s'), rewards from the
        # truth; the links draw from their own generator. They take the eager act-and-store path.
        self.radio = None if st.links.perfect else Links(st.links, seed=env_seed(seeds) + 5_555_555)
        self._fused_step = self._build_fused_step() if cfg.compile and self.radio is None else None
        self.obs = None
        self.device = dev
        self._sigma, self._sigma_t = math.nan, torch.tensor(math.nan)
        w = cfg.window
        self.win_reward = torch.zeros(self.size, w, dtype=torch.float64, device=dev)  # per-episode sums, ring
        self.win_steps = torch.zeros(self.size, w, dtype=torch.float64, device=dev)
        self.win_coll = torch.zeros(self.size, w, dtype=torch.float64, device=dev)
        self.reset_episode_stats()
        self.reset_log_stats()

    def reset_episode_stats(self) -> None:
        p, dev = self.size, self.device
        self.ep_reward = torch.zeros(p, dtype=torch.float64, device=dev)
        self.ep_steps = torch.zeros(p, dtype=torch.float64, device=dev)
        self.ep_coll = torch.zeros(p, dtype=torch.float64, device=dev)

    def reset_log_stats(self) -> None:
        p, dev = self.size, self.device
        self.log_closs = torch.zeros(p, dtype=torch.float64, device=dev)
        self.log_aloss = torch.zeros(p, dtype=torch.float64, device=dev)
        self.log_pos = torch.zeros(p, dtype=torch.float64, device=dev)
        self.log_updates = 0

    def begin_episode(self) -> None:
        self.obs = self.env.reset()  # n drawn from [min_followers, max_followers] per flock
        if self.radio is not None:
            self.radio.reset(self.env.flock)
            self.obs = self.radio.observe(self.env.flock)
        self.reset_episode_stats()

    def step(self, sigma: float, update: bool, batch_size: int, where: Callable[[], str] = lambda: "") -> bool:
        """One decision step for every run of the group; returns True if an update ran.

        ``where`` describes the step for an error message; it is only called if one is raised.
        """
        obs = self.obs
        n = obs.s_e.shape[1]
        noise = torch.stack([torch.randn(n, 2, generator=g, device=self.device) for g in self.gens])
        if sigma != self._sigma:
            self._sigma, self._sigma_t = sigma, sigma * self._sigma_unit  # [2]
        if self._fused_step is not None:
            filled = self._act_and_store(noise, where)
        else:
            a = self.learner.explore(obs.s_e, obs.s_o, obs.s_o_mask, noise, self._sigma_t, self.high)  # [P, N, 2]
            res = self.env.step(a)
            nxt, self.obs = res.next_obs, res.obs
            if self.radio is not None:  # s' of those who acted and s of the next step, as received
                self.radio.deliver(self.env.flock)
                nxt, self.obs = self.radio.view(res.acted), self.radio.view(self.env.flock.active)
            r = learner_reward(res.reward, *self.near)
            self.replay.add(
                res.acted, obs.s_e, obs.s_o, obs.s_o_mask, a, r, nxt.s_e, nxt.s_o, nxt.s_o_mask
            )  # Algorithm 1, line 14: every follower's tuple goes into the shared memory
            _add_episode_stats(self.ep_reward, self.ep_steps, self.ep_coll, res.acted, res.reward)
            filled = int(self.replay.size.min())
        if not update or filled < self.learning_starts:
            return False
        stats = self.learner.update_from(self.replay, self.replay.sample_indices(batch_size, self.gens))
        cl, al = stats.critic_loss.to(torch.float64), stats.actor_loss.to(torch.float64)
        if not bool(stats.finite):
            bad = int((~(torch.isfinite(cl) & torch.isfinite(al))).nonzero()[0])
            raise TrainingError(f"non-finite loss in run {run_name(self.embedding, self.seeds[bad])} at {where()}")
        self.log_closs += cl
        self.log_aloss += al
        self.log_pos += stats.positive_fraction.to(torch.float64)
        self.log_updates += 1
        return True

    def _act_and_store(self, noise: torch.Tensor, where: Callable[[], str]) -> int:
        """Acting, the environment step, the replay write and the episode sums as two compiled calls.

        The same operations as the unfused branch of :meth:`step`, in the same order, with the
        randomness drawn outside the graphs in the same order from the same generators. The first
        call acts and flies the step; the environment then installs it (spawning joiners and taking
        the leader's next command, which s' shows); the second builds s' and its reward and writes
        the replay. Returns the smallest replay fill over the runs.
        """
        obs, env = self.obs, self.env
        f = env.flock
        act_and_fly, store = self._fused_step
        sp_l, eta = f.draw()
        with torch.no_grad():
            a, tr, finite = act_and_fly(
                self.learner.flat_a.flat,
                (obs.s_e, obs.s_o, obs.s_o_mask, noise, self._sigma_t, self.high),
                (f.state, f.setpoint, f.active, sp_l, eta, f.t, f.join_step, f.leave_step, f.dyn),
            )
            if not bool(finite):
                bad = int((~torch.isfinite(a).all(-1) & f.active).any(-1).nonzero()[0])
                raise TrainingError(
                    f"non-finite action in run {run_name(self.embedding, self.seeds[bad])} at {where()}"
                )
            change, changed = env.install(tr)
            next_obs, reward, filled = store(
                (obs.s_e, obs.s_o, obs.s_o_mask, a),
                (f.leader_state, f.leader_command, f.follower_state, change.acted),
                (self.replay._store, self.replay.pos, self.replay.size),
                (self.ep_reward, self.ep_steps, self.ep_coll),
            )
        self.obs = env.result(next_obs, reward, change, changed).obs
        return int(filled)

    def _build_fused_step(self) -> tuple[Callable, Callable]:
        explore, physics, outcome = self.learner.explore_fn, self.env.physics_fn, self.env.outcome_fn
        add = self.replay.add_fn
        dtype = self.env.flock.dtype
        near = self.near

        def act_and_fly(theta_a, acting, env):
            s_e, s_o, mask, noise, sigma, high = acting
            state, setpoint, active, sp_l, eta, t, join_step, leave_step, dyn = env
            a = explore(theta_a, s_e, s_o, mask, noise, sigma, high)  # [P, N, 2]
            finite = (torch.isfinite(a).all(-1) | ~active).all()  # inactive slots are ignored, as in check_actions
            tr = physics(state, setpoint, a.to(dtype), active, sp_l, eta, t, join_step, leave_step, dyn)
            return a, tr, finite

        def store(transition, after, replay, stats):
            s_e, s_o, mask, a = transition
            leader, command, followers, acted = after
            nxt, reward = outcome(leader, command, followers, acted)
            st, pos, size = replay
            r = learner_reward(reward, *near)
            add(st, pos, size, acted, (s_e, s_o, mask, a, r, nxt.s_e, nxt.s_o, nxt.s_o_mask))
            _add_episode_stats(*stats, acted, reward)
            return nxt, reward, size.min()

        return compile_static(act_and_fly, fullgraph=True), compile_static(store, fullgraph=True)

    def end_episode(self, episode: int) -> None:
        k = episode % self.win_reward.shape[1]
        self.win_reward[:, k] = self.ep_reward
        self.win_steps[:, k] = self.ep_steps
        self.win_coll[:, k] = self.ep_coll

    def window_metrics(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per run: G_Avg (eq. 9, reward per follower-step) and collision rate [%] over the window."""
        steps = self.win_steps.sum(1).clamp(min=1)
        return self.win_reward.sum(1) / steps, 100 * self.win_coll.sum(1) / steps

    def state_dict(self) -> dict[str, Any]:
        return {
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict(),
            "env_generator": self.env.flock.generator.get_state(),
            "run_generators": {str(i): g.get_state() for i, g in enumerate(self.gens)},
            "window": {"reward": self.win_reward, "steps": self.win_steps, "coll": self.win_coll},
            **({"links_generator": self.radio.generator.get_state()} if self.radio is not None else {}),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.learner.load_state_dict(st["learner"])
        self.replay.load_state_dict(st["replay"])
        self.env.flock.generator.set_state(st["env_generator"])
        for i, g in enumerate(self.gens):
            g.set_state(st["run_generators"][i])
        for k, attr in (("reward", "win_reward"), ("steps", "win_steps"), ("coll", "win_coll")):
            getattr(self, attr).copy_(st["window"][k])
        if self.radio is not None:
            self.radio.generator.set_state(st["links_generator"])

    def member_weights(self, i: int) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        actor = self.learner.actor.member(i, self.templates[0])
        critic = self.learner.critic.member(i, self.templates[1])
        return _plain(actor.state_dict()), _plain(critic.state_dict())


def learner_reward(reward: Reward, near_penalty: float, near_distance: float) -> torch.Tensor:
    """``[P, N]`` the reward the learner stores: eq. (8), plus the optional ``near_penalty`` (TrainConfig)."""
    if near_penalty == 0:
        return reward.total
    return reward.total - near_penalty * (1 - reward.min_gap / near_distance).clamp(min=0)


def _add_episode_stats(ep_reward, ep_steps, ep_coll, acted: torch.Tensor, reward) -> None:
    """In place: add one step's reward, follower-steps and collisions of the followers that acted."""
    w = acted.to(torch.float64)
    ep_reward += (reward.total.to(torch.float64) * w).sum(1)
    ep_steps += w.sum(1)
    ep_coll += (reward.collided.to(torch.float64) * w).sum(1)


def _plain(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous().clone() for k, v in sd.items()}


def _warm_start(actor: Actor, critic: Critic, run: Path) -> None:
    """Load a run's final actor and critic weights (``Settings.init``) into fresh networks."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    for net, name in ((actor, "actor"), (critic, "critic")):
        path = run / f"{name}.safetensors"
        try:
            net.load_state_dict(load_file(str(path)))
        except (OSError, SafetensorError, RuntimeError) as e:
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ConfigError(f"--init: {path} cannot start this run ({first})") from None
