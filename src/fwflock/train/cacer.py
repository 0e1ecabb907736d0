"""PS-CACER's update (Algorithm 1, lines 17-24) for P runs of one architecture at once.

Per run, on a minibatch of N_b transitions:

- TD error ``delta_k = r_k + gamma V(s'_k) - V(s_k)``, no gradient through the target;
- critic loss ``mean_k delta_k^2``;
- actor loss ``mean over {k : delta_k > 0} of ||a_k - Act(s_k)||^2`` (the positive-TD scheme of
  CACER), and no actor step at all when no sample has ``delta_k > 0``.

The actor is trained on the TD errors of the critic *before* the critic's own step, as in the
algorithm (lines 19-24). The critic evaluates s and s' in one pass on their concatenation, and the
positive-TD selection is a float mask, so shapes never depend on the data.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

from fwflock.nets.population import Population
from fwflock.train.optim import StackedAdam, step_together
from fwflock.train.replay import Batch, ReplayBuffer, gather


class Single(nn.Module):
    """One network behind the population interface: inputs and outputs carry a leading P = 1."""

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module
        self.size = 1

    def forward(self, *inputs: Tensor) -> Tensor:
        return self.module(*(x[0] for x in inputs)).unsqueeze(0)

    def member(self, i: int, template: nn.Module) -> nn.Module:
        assert i == 0
        return self.module


def stack(modules: list[nn.Module]) -> nn.Module:
    """A :class:`Single` for one module, a :class:`~fwflock.nets.Population` for several."""
    return Single(modules[0]) if len(modules) == 1 else Population(modules)


class UpdateStats(NamedTuple):
    """Per-run statistics of one update, each ``[P]``."""

    critic_loss: Tensor
    actor_loss: Tensor
    positive_fraction: Tensor
    finite: Tensor
    """0-dim bool: every run's losses are finite."""


def td_errors(critic: nn.Module, batch: Batch, gamma: float) -> Tensor:
    """``[P, B]`` TD errors; V(s) and V(s') come from one critic pass on [s; s']."""
    b = batch.s_e.shape[1]
    v = critic(
        torch.cat((batch.s_e, batch.s2_e), 1),
        torch.cat((batch.s_o, batch.s2_o), 1),
        torch.cat((batch.mask, batch.mask2), 1),
    )  # [P, 2B]
    v_s, v_s2 = v[:, :b], v[:, b:]
    return batch.reward + gamma * v_s2.detach() - v_s  # Algorithm 1, line 19


def losses(actor: nn.Module, critic: nn.Module, batch: Batch, gamma: float) -> tuple[Tensor, Tensor, Tensor]:
    """Per-run (critic loss, actor loss, positive-TD mask), the losses ``[P]``, the mask ``[P, B]``."""
    delta = td_errors(critic, batch, gamma)
    critic_loss = delta.pow(2).mean(1)  # line 24: (1/N_b) sum_k delta_k^2
    positive = (delta.detach() > 0).to(delta.dtype)  # line 20: D' = {k : delta_k > 0}
    err = (batch.action - actor(batch.s_e, batch.s_o, batch.mask)).pow(2).sum(-1)  # ||a_k - Act(s_k)||^2
    actor_loss = (positive * err).sum(1) / positive.sum(1).clamp(min=1.0)  # line 23, mean over D'
    return critic_loss, actor_loss, positive


def explore_clip(action: Tensor, noise: Tensor, sigma: Tensor, high: Tensor) -> Tensor:
    """Executed actions ``clip(a + sigma * high * noise, -high, high)`` (Algorithm 1, line 11)."""
    return torch.maximum(torch.minimum(action + sigma * high * noise, high), -high)


class Learner:
    """Actor, critic and their Adam optimizers for P runs of one architecture.

    Args:
        actors, critics: the P initial networks (one per run).
        lr_actor, lr_critic: Adam learning rates.
        gamma: discount.
        reward_scale: rewards are multiplied by this before the TD error (1 = the paper).

    This is the eager reference; :class:`~fwflock.train.fused.FusedLearner` is the compiled engine.
    """

    def __init__(
        self,
        actors: list[nn.Module],
        critics: list[nn.Module],
        lr_actor: float,
        lr_critic: float,
        gamma: float,
        reward_scale: float = 1.0,
    ) -> None:
        self.size = len(actors)
        self.actor, self.critic = stack(actors), stack(critics)
        self.gamma = gamma
        self.reward_scale = reward_scale
        self._losses = losses  # an attribute, so that a test can poison the losses
        self._init_optimizers(lr_actor, lr_critic)

    def _init_optimizers(self, lr_actor: float, lr_critic: float) -> None:
        self.actor_opt = StackedAdam(self.actor.parameters(), self.size, lr_actor)
        self.critic_opt = StackedAdam(self.critic.parameters(), self.size, lr_critic)

    def act(self, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
        """Deterministic actions ``[P, K, 2]`` for observations ``[P, K, ...]``."""
        with torch.no_grad():
            return self.actor(s_e, s_o, mask)

    def explore(self, s_e: Tensor, s_o: Tensor, mask: Tensor, noise: Tensor, sigma: Tensor, high: Tensor) -> Tensor:
        """Executed actions ``clip(Act(s) + sigma * high * noise, -high, high)`` (Algorithm 1, line 11)."""
        return explore_clip(self.act(s_e, s_o, mask), noise, sigma, high)

    def update_from(self, replay: ReplayBuffer, idx: Tensor) -> UpdateStats:
        """One update of every run on its minibatch at slots ``idx [P, B]`` of ``replay``."""
        return self.update(gather(replay._store, idx, replay._sizes, replay.others))

    def update(self, batch: Batch) -> UpdateStats:
        """One PS-CACER update of every run on its own minibatch."""
        if self.reward_scale != 1.0:
            batch = batch._replace(reward=batch.reward * self.reward_scale)
        critic_loss, actor_loss, positive = self._losses(self.actor, self.critic, batch, self.gamma)
        self.actor_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        (critic_loss.sum() + actor_loss.sum()).backward()  # runs and networks do not share weights
        n_pos = positive.sum(1)
        self._step_optimizers(n_pos > 0)
        cl, al = critic_loss.detach(), actor_loss.detach()
        return UpdateStats(cl, al, n_pos / positive.shape[1], torch.isfinite(cl).all() & torch.isfinite(al).all())

    def _step_optimizers(self, actor_active: Tensor) -> None:
        """Line 23: no actor step for a run without delta > 0; both networks' steps in one call."""
        step_together([(self.actor_opt, actor_active), (self.critic_opt, None)])

    def load_state_dict(self, sd: dict) -> None:
        self.actor.load_state_dict(sd["actor"])
        self.critic.load_state_dict(sd["critic"])
        self.actor_opt.load_state_dict(_opt_state(sd["actor_opt"]))
        self.critic_opt.load_state_dict(_opt_state(sd["critic_opt"]))

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
        }


def _opt_state(d: dict) -> dict:
    """Optimizer state as torch expects it after a round trip through the checkpoint format."""
    return {"state": d.get("state", {}), "param_groups": d["param_groups"]}
