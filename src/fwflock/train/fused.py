"""The fused PS-CACER update: the whole of Algorithm 1's lines 17-24 as one compiled graph.

:class:`~fwflock.train.cacer.Learner` runs the losses, autograd's backward and Adam as separate
calls. On this problem's small networks each call costs more in framework overhead (guards on
every parameter, the autograd engine, one kernel per parameter and Adam buffer) than in
arithmetic. :class:`FusedLearner` computes exactly the same update with

- every parameter of a network stored as a view of one flat ``[P, n]`` tensor (as are Adam's
  two moments), so the compiled graph has a handful of inputs and Adam is three loops over
  contiguous memory;
- the gradients taken with ``torch.func.grad`` inside the compiled function, so forward,
  backward, the positive-TD mask and both Adam steps are one graph with no autograd engine;
- V(s') evaluated without gradient tracking in its own pass, so the backward covers the N_b
  samples of s only (the concatenated pass of the reference backpropagates zeros through N_b
  more);
- the finiteness check of the losses folded into the graph.

The modules stay ordinary ``nn.Module`` objects whose parameters alias the flat tensors, so
acting, ``state_dict`` and checkpoints work as before, in the same format.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn
from torch.func import functional_call, grad

from fwflock.compiling import compile_static
from fwflock.train.cacer import Learner, UpdateStats, explore_clip
from fwflock.train.replay import Batch, ReplayBuffer, gather


class FlatParams:
    """The parameters of ``module`` (P runs, stacked or P = 1) as views of one ``[P, n]`` tensor.

    After construction every parameter's ``.data`` is a view into :attr:`flat`, so writing to the
    flat tensor updates the module and ``load_state_dict`` on the module writes the flat tensor.
    """

    def __init__(self, module: nn.Module, runs: int) -> None:
        self.runs = runs
        named = list(module.named_parameters())
        self.names = [k for k, _ in named]
        stacked = runs > 1
        self.shapes = [tuple(p.shape[1:]) if stacked else tuple(p.shape) for _, p in named]
        self.sizes = [int(torch.Size(s).numel()) for s in self.shapes]
        self.stacked = stacked
        p0 = named[0][1]
        self.flat = torch.empty(runs, sum(self.sizes), dtype=p0.dtype, device=p0.device)
        for (_, p), view in zip(named, self.views(self.flat)):
            view.copy_(p.detach())
            p.data = view

    def views(self, flat: Tensor) -> list[Tensor]:
        """Each parameter as a view of ``flat`` (or of a gradient with the same layout)."""
        out = []
        for chunk, shape in zip(flat.split(self.sizes, dim=1), self.shapes):
            out.append(chunk.reshape(self.runs, *shape) if self.stacked else chunk.reshape(shape))
        return out

    def as_dict(self, flat: Tensor) -> dict[str, Tensor]:
        return dict(zip(self.names, self.views(flat)))


def _adam(
    p: Tensor, g: Tensor, m: Tensor, v: Tensor, t: Tensor, on: Tensor, lr: float, b1: float, b2: float, eps: float
) -> tuple[Tensor, Tensor]:
    """In place, for the rows ``on [P]``: one Adam step on flat ``[P, n]`` tensors, counts ``t [P]``."""
    t.add_(on.to(t.dtype))
    step_size = (lr / (1 - b1**t)).unsqueeze(1)  # [P, 1]; t >= 1 wherever ``on``
    inv_bc2_sqrt = (1 - b2**t).rsqrt().unsqueeze(1)
    keep = on.unsqueeze(1)
    m_new = m * b1 + g * (1 - b1)
    v_new = v * b2 + g * g * (1 - b2)
    # torch.optim.Adam's step, p - lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps), with the per-run division
    # by sqrt(bc2) as a multiplication: one division per element instead of two (same up to rounding).
    stepped = p - step_size * m_new / (v_new.sqrt() * inv_bc2_sqrt + eps)
    p.copy_(torch.where(keep, stepped, p))
    m.copy_(torch.where(keep, m_new, m))
    v.copy_(torch.where(keep, v_new, v))
    return step_size, inv_bc2_sqrt  # returned so that the compiled graph computes them once, not per element


def _update(
    actor: nn.Module,
    critic: nn.Module,
    fa: FlatParams,
    fc: FlatParams,
    buffers_a: dict[str, Tensor],
    buffers_c: dict[str, Tensor],
    gamma: float,
    reward_scale: float,
    lr_a: float,
    lr_c: float,
    betas: tuple[float, float],
    eps: float,
) -> Callable[..., tuple[Tensor, Tensor, Tensor, Tensor]]:
    """The update as a function of flat tensors only (what gets compiled)."""
    b1, b2 = betas

    def critic_loss(theta_c: Tensor, batch: Batch) -> tuple[Tensor, Tensor]:
        state = {**fc.as_dict(theta_c), **buffers_c}
        v_s = functional_call(critic, state, (batch.s_e, batch.s_o, batch.mask))  # [P, B]
        with torch.no_grad():
            v_s2 = functional_call(critic, state, (batch.s2_e, batch.s2_o, batch.mask2))
        delta = batch.reward * reward_scale + gamma * v_s2 - v_s  # Algorithm 1, line 19
        loss = delta.pow(2).mean(1)  # line 24, per run
        return loss.sum(), (loss, delta)

    def actor_loss(theta_a: Tensor, batch: Batch, positive: Tensor) -> tuple[Tensor, Tensor]:
        a = functional_call(actor, {**fa.as_dict(theta_a), **buffers_a}, (batch.s_e, batch.s_o, batch.mask))
        err = (batch.action - a).pow(2).sum(-1)  # ||a_k - Act(s_k)||^2
        loss = (positive * err).sum(1) / positive.sum(1).clamp(min=1.0)  # line 23, mean over D'
        return loss.sum(), loss

    def update(
        theta_a: Tensor,
        theta_c: Tensor,
        m_a: Tensor,
        v_a: Tensor,
        t_a: Tensor,
        m_c: Tensor,
        v_c: Tensor,
        t_c: Tensor,
        batch: Batch,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        g_c, (c_loss, delta) = grad(critic_loss, has_aux=True)(theta_c, batch)
        positive = (delta > 0).to(delta.dtype)  # line 20: D' = {k : delta_k > 0}
        g_a, a_loss = grad(actor_loss, has_aux=True)(theta_a, batch, positive)
        n_pos = positive.sum(1)
        factors_a = _adam(theta_a, g_a, m_a, v_a, t_a, n_pos > 0, lr_a, b1, b2, eps)  # no step when D' is empty
        factors_c = _adam(theta_c, g_c, m_c, v_c, t_c, torch.ones_like(n_pos, dtype=torch.bool), lr_c, b1, b2, eps)
        finite = torch.isfinite(c_loss).all() & torch.isfinite(a_loss).all()
        return c_loss, a_loss, n_pos / positive.shape[1], finite, factors_a, factors_c

    return update


def _compile(fn: Callable) -> Callable:
    """One static graph; the C++ wrapper calls its ~100 kernels without a Python step between them."""
    return compile_static(fn, cpp_wrapper=True, fullgraph=True)


class FusedLearner(Learner):
    """:class:`~fwflock.train.cacer.Learner` with the update fused into one compiled call.

    The same algorithm, losses and Adam; the optimizers' states live in flat tensors and are
    exposed in :class:`~fwflock.train.optim.StackedAdam`'s checkpoint format.
    """

    def __init__(
        self,
        actors: list[nn.Module],
        critics: list[nn.Module],
        lr_actor: float,
        lr_critic: float,
        gamma: float,
        reward_scale: float = 1.0,
        compile: bool = True,
    ) -> None:
        super().__init__(actors, critics, lr_actor, lr_critic, gamma, reward_scale)
        buffers_a, buffers_c = dict(self.actor.named_buffers()), dict(self.critic.named_buffers())
        fn = _update(
            self.actor,
            self.critic,
            self.flat_a,
            self.flat_c,
            buffers_a,
            buffers_c,
            gamma,
            reward_scale,
            lr_actor,
            lr_critic,
            self.betas,
            self.eps,
        )
        self._fused = _compile(fn) if compile else fn
        actor, fa_views = self.actor, self.flat_a

        def act(theta_a: Tensor, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
            return functional_call(actor, {**fa_views.as_dict(theta_a), **buffers_a}, (s_e, s_o, mask))

        def explore(
            theta_a: Tensor, s_e: Tensor, s_o: Tensor, mask: Tensor, noise: Tensor, sigma: Tensor, high: Tensor
        ):
            return explore_clip(act(theta_a, s_e, s_o, mask), noise, sigma, high)

        self._compile = compile
        self._update_fn = fn
        self.explore_fn = explore
        """Acting as a pure function of the flat actor weights, for a caller's own compiled step."""
        self._act = _compile(act) if compile else act
        self._explore = _compile(explore) if compile else explore
        self._from: Callable | None = None

    def act(self, s_e: Tensor, s_o: Tensor, mask: Tensor) -> Tensor:
        with torch.no_grad():
            return self._act(self.flat_a.flat, s_e, s_o, mask)

    def explore(self, s_e: Tensor, s_o: Tensor, mask: Tensor, noise: Tensor, sigma: Tensor, high: Tensor) -> Tensor:
        with torch.no_grad():
            return self._explore(self.flat_a.flat, s_e, s_o, mask, noise, sigma, high)

    def update_from(self, replay: ReplayBuffer, idx: Tensor) -> UpdateStats:
        """The minibatch gather happens inside the compiled graph too."""
        if self._from is None:
            sizes, others, fn = replay._sizes, replay.others, self._update_fn

            def update_from(*args: Tensor) -> tuple[Tensor, ...]:
                *state, store, idx = args
                return fn(*state, gather(store, idx, sizes, others))

            self._from = _compile(update_from) if self._compile else update_from
        with torch.no_grad():
            c_loss, a_loss, pos, finite, *_ = self._from(*self._state(), replay._store, idx)
        return UpdateStats(c_loss, a_loss, pos, finite)

    def _state(self) -> tuple[Tensor, ...]:
        return (self.flat_a.flat, self.flat_c.flat, self.m_a, self.v_a, self.t_a, self.m_c, self.v_c, self.t_c)

    def update(self, batch: Batch) -> UpdateStats:
        with torch.no_grad():
            c_loss, a_loss, pos, finite, *_ = self._fused(*self._state(), batch)
        return UpdateStats(c_loss, a_loss, pos, finite)

    def _init_optimizers(self, lr_actor: float, lr_critic: float) -> None:
        """Flat parameters, Adam moments and step counts in place of the reference's StackedAdams."""
        p = self.size
        self.flat_a = FlatParams(self.actor, p)
        self.flat_c = FlatParams(self.critic, p)
        self.lr_actor, self.lr_critic = lr_actor, lr_critic
        self.betas, self.eps = (0.9, 0.999), 1e-8
        fa, fc = self.flat_a.flat, self.flat_c.flat
        self.m_a, self.v_a = torch.zeros_like(fa), torch.zeros_like(fa)
        self.m_c, self.v_c = torch.zeros_like(fc), torch.zeros_like(fc)
        self.t_a = torch.zeros(p, dtype=torch.float32, device=fa.device)
        self.t_c = torch.zeros(p, dtype=torch.float32, device=fa.device)

    # --- checkpoints, in StackedAdam's format ---------------------------------------------------
    def _opt_state(self, flat: FlatParams, m: Tensor, v: Tensor, t: Tensor, lr: float) -> dict:
        state = {
            i: {"step": t.clone(), "exp_avg": a.clone(), "exp_avg_sq": b.clone()}  # copies, not live views
            for i, (a, b) in enumerate(zip(flat.views(m), flat.views(v)))
        }
        group = {"lr": lr, "betas": self.betas, "eps": self.eps, "params": list(range(len(flat.names)))}
        return {"state": state, "param_groups": [group]}

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_opt": self._opt_state(self.flat_a, self.m_a, self.v_a, self.t_a, self.lr_actor),
            "critic_opt": self._opt_state(self.flat_c, self.m_c, self.v_c, self.t_c, self.lr_critic),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.actor.load_state_dict(sd["actor"])  # writes through the views into the flat tensors
        self.critic.load_state_dict(sd["critic"])
        for key, flat, m, v, t in (
            ("actor_opt", self.flat_a, self.m_a, self.v_a, self.t_a),
            ("critic_opt", self.flat_c, self.m_c, self.v_c, self.t_c),
        ):
            _load_moments(sd[key], flat, m, v, t)


def _load_moments(opt: dict, flat: FlatParams, m: Tensor, v: Tensor, t: Tensor) -> None:
    """Copy a StackedAdam / torch Adam state dict into the flat moments and step counts."""
    state = {int(k): s for k, s in opt.get("state", {}).items()}
    n = len(flat.names)
    if state and set(state) != set(range(n)):
        raise ValueError(f"optimizer state has {len(state)} parameters, expected {n}")
    m.zero_()
    v.zero_()
    t.zero_()
    steps = []
    for i, (dm, dv) in enumerate(zip(flat.views(m), flat.views(v))):
        if i not in state:
            continue
        s = state[i]
        dm.copy_(s["exp_avg"])
        dv.copy_(s["exp_avg_sq"])
        steps.append(torch.as_tensor(s["step"], dtype=torch.float32).reshape(-1).expand(t.shape[0]))
    if steps:
        if any(not torch.equal(x, steps[0]) for x in steps[1:]):
            raise ValueError("optimizer state has different step counts per parameter")
        t.copy_(steps[0])
