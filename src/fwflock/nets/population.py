"""P independent copies of one network, stacked, for training P runs in lockstep.

The copies' parameters are stacked along a new leading dimension (``stack_module_state``), and
one ``functional_call`` runs the network once with the stacked weights: every dense layer is a
:class:`~fwflock.nets.base.Dense`, which multiplies each copy's slice of the batch by its own
weights in one batched matmul, and every other op of the networks acts on trailing dimensions
only. Inputs carry a leading ``[P, ...]`` dimension, one slice per copy. Buffers (normalization
constants, action bounds) are shared: they are fixed by the configs, the same for every copy.

Adam is elementwise, so a single optimizer over the stacked parameters updates each copy exactly
as its own optimizer would (as long as nothing couples the copies, such as clipping by a global
gradient norm). All copies must have the same architecture; runs with different embeddings form
different populations.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torch.func import functional_call, stack_module_state


def _key(name: str) -> str:
    return name.replace(".", "__")


class Population(nn.Module):
    """Stacked copies of ``modules`` (identical architectures, independent weights).

    Args:
        modules: the P initial copies; their weights are copied, the modules are not kept.
    """

    _base: nn.Module  # the architecture on the meta device, set past nn.Module's __setattr__

    def __init__(self, modules: Sequence[nn.Module]) -> None:
        super().__init__()
        if not modules:
            raise ValueError("a population needs at least one module")
        shapes = [{k: v.shape for k, v in m.state_dict().items()} for m in modules]
        if any(s != shapes[0] for s in shapes[1:]):
            raise ValueError("all population members must have the same architecture")
        for m in modules[1:]:
            for (k, a), b in zip(modules[0].named_buffers(), m.buffers()):
                if not torch.equal(a, b):
                    raise ValueError(f"population members must share buffer {k!r} (a config constant)")
        self.size = len(modules)
        params, _ = stack_module_state(list(modules))
        self._names = list(params)
        self.stacked = nn.ParameterDict({_key(k): nn.Parameter(v.detach().clone()) for k, v in params.items()})
        self._buffer_names = [k for k, _ in modules[0].named_buffers()]
        for k, v in modules[0].named_buffers():
            self.register_buffer("buf__" + _key(k), v.clone())
        base = copy.deepcopy(modules[0]).to("meta")  # structure only; tensors come from this module
        object.__setattr__(self, "_base", base)  # not a submodule: keeps it out of parameters()

    def _state(self) -> dict[str, Tensor]:
        out = {k: self.stacked[_key(k)] for k in self._names}
        out.update({k: getattr(self, "buf__" + _key(k)) for k in self._buffer_names})
        return out

    def forward(self, *inputs: Tensor) -> Tensor:
        """Run every copy on its own slice: each input is ``[P, ...]``; so is the output."""
        return functional_call(self._base, self._state(), inputs)

    def member(self, i: int, template: nn.Module) -> nn.Module:
        """Copy ``i`` as an ordinary module (``template`` gives the architecture)."""
        state = {k: (v[i] if k in self._names else v).detach().clone() for k, v in self._state().items()}
        m = copy.deepcopy(template)
        m.load_state_dict(state)
        return m


__all__ = ["Population"]
