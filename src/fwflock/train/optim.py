"""Adam for P stacked runs, where each run may skip a step (PS-CACER's "no actor step" case).

PS-CACER takes no actor step on a minibatch without positive TD errors (Algorithm 1, line 23).
With P runs stacked into one tensor per parameter, ``torch.optim.Adam`` can only step all runs or
none. :class:`StackedAdam` is Adam (Kingma & Ba, 2015; the same update as ``torch.optim.Adam`` with
default options) with a step counter per run and an ``active`` mask: a run that is not active
keeps its weights, moments and step count exactly. It is elementwise, so it matches P separate
Adam optimizers.

Parameters are either stacked (``[P, ...]``, from :class:`~fwflock.nets.Population`) or one run's
own (``P = 1``). Pass ``compile=True`` to fuse the whole step into a few kernels.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor


def _adam_step(
    params: list[Tensor],
    grads: list[Tensor],
    exp_avgs: list[Tensor],
    exp_avg_sqs: list[Tensor],
    steps: list[Tensor],
    actives: list[Tensor],
    lrs: list[float],
    beta1: float,
    beta2: float,
    eps: float,
) -> None:
    """In place: one Adam step per tensor where its ``active [P]``; a run's slice sits on dim 0."""
    for p, g, m, v, t, active, lr in zip(params, grads, exp_avgs, exp_avg_sqs, steps, actives, lrs):
        t.add_(active.to(t.dtype))
        on = active.reshape((-1,) + (1,) * (p.dim() - 1))  # [P, 1, ...]; [1, 1, ...] for one run
        bc1 = (1 - beta1**t).reshape(on.shape)  # bias corrections; t >= 1 wherever ``on``
        bc2 = (1 - beta2**t).reshape(on.shape)
        m_new = m * beta1 + g * (1 - beta1)
        v_new = v * beta2 + g * g * (1 - beta2)
        stepped = p - (lr / bc1) * m_new / (v_new.sqrt() / bc2.sqrt() + eps)  # torch.optim.Adam's order
        p.copy_(torch.where(on, stepped, p))
        m.copy_(torch.where(on, m_new, m))
        v.copy_(torch.where(on, v_new, v))


_compiled_step = None


def step_together(steps: list[tuple[StackedAdam, Tensor | None]]) -> None:
    """Step several :class:`StackedAdam` optimizers (each with its own ``active`` mask) in one call.

    The same update as calling each one's :meth:`StackedAdam.step`; with ``compile``, one compiled
    call instead of one per optimizer (the per-call overhead is most of an optimizer step here).
    """
    global _compiled_step
    lists: tuple[list, ...] = ([], [], [], [], [], [], [])
    hyper = set()
    for opt, active in steps:
        for part, more in zip(lists, opt._gather(active)):
            part.extend(more)
        hyper.update((*g["betas"], g["eps"]) for g in opt.param_groups)
    if not lists[0]:
        return
    if len(hyper) != 1:
        raise ValueError("step_together needs the same betas and eps in every optimizer")
    beta1, beta2, eps = hyper.pop()
    fn = _adam_step
    if any(opt.compile for opt, _ in steps):
        if _compiled_step is None:
            _compiled_step = torch.compile(_adam_step, dynamic=False)
        fn = _compiled_step
    with torch.no_grad():
        fn(*lists, beta1, beta2, eps)


class StackedAdam(torch.optim.Optimizer):
    """Adam over the parameters of P stacked runs, with a per-run step mask.

    Args:
        params: the parameters (all stacked with leading P, or all one run's own with P = 1).
        runs: P.
        lr, betas, eps: as in ``torch.optim.Adam``.
        compile: ``torch.compile`` the step.
    """

    def __init__(
        self,
        params: Iterable[Tensor],
        runs: int,
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        compile: bool = False,
    ) -> None:
        super().__init__(list(params), {"lr": lr, "betas": betas, "eps": eps})
        self.runs = runs
        self.compile = compile

    def _gather(self, active: Tensor | None) -> tuple[list, ...]:
        """The tensors of one step: params, grads, moments, step counts, masks and learning rates."""
        out: tuple[list, ...] = ([], [], [], [], [], [], [])
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            dev = params[0].device
            on = torch.ones(self.runs, dtype=torch.bool, device=dev) if active is None else active.to(dev)
            for p in params:
                st = self.state[p]
                if not st:
                    st["step"] = torch.zeros(self.runs, dtype=torch.float32, device=p.device)
                    st["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    st["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                elif st["step"].dim() == 0:  # a torch.optim.Adam state: one run, scalar count
                    st["step"] = st["step"].reshape(1).to(torch.float32)
                for part, x in zip(out, (p, p.grad, st["exp_avg"], st["exp_avg_sq"], st["step"], on, group["lr"])):
                    part.append(x)
        return out

    @torch.no_grad()
    def step(self, active: Tensor | None = None) -> None:  # type: ignore[override]
        """One Adam step for the runs where ``active [P]`` is True (all runs if None)."""
        step_together([(self, active)])
