"""P independent copies of one network, stacked, for training P runs in lockstep.

Built on ``torch.func``: the copies' parameters are stacked along a new leading dimension
(``stack_module_state``) and the forward pass is ``vmap`` over ``functional_call``. Inputs carry a
leading ``[P, ...]`` dimension, one slice per copy. Adam is elementwise, so a single optimizer over
the stacked parameters updates each copy exactly as its own optimizer would (as long as nothing
couples the copies, such as clipping by a global gradient norm).

All copies must have the same architecture (same embedding and widths); runs with different
embeddings form different populations.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

from torch import Tensor, nn
from torch.func import functional_call, stack_module_state, vmap


def _key(name: str) -> str:
    return name.replace(".", "__")


class Population(nn.Module):
    """Stacked copies of ``modules`` (identical architectures, independent weights).

    Args:
        modules: the P initial copies; their weights are copied, the modules are not kept.
    """

    def __init__(self, modules: Sequence[nn.Module]) -> None:
        super().__init__()
        if not modules:
            raise ValueError("a population needs at least one module")
        shapes = [{k: v.shape for k, v in m.state_dict().items()} for m in modules]
        if any(s != shapes[0] for s in shapes[1:]):
            raise ValueError("all population members must have the same architecture")
        self.size = len(modules)
        params, buffers = stack_module_state(list(modules))
        self._names = list(params)
        self._buffer_names = list(buffers)
        self.stacked = nn.ParameterDict({_key(k): nn.Parameter(v.detach().clone()) for k, v in params.items()})
        for k, v in buffers.items():
            self.register_buffer("buf__" + _key(k), v.clone())
        base = copy.deepcopy(modules[0]).to("meta")  # structure only; weights come from `stacked`
        object.__setattr__(self, "_base", base)  # not a submodule: keeps it out of parameters()

    def _state(self) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        params = {k: self.stacked[_key(k)] for k in self._names}
        buffers = {k: getattr(self, "buf__" + _key(k)) for k in self._buffer_names}
        return params, buffers

    def forward(self, *inputs: Tensor) -> Tensor:
        """Run every copy on its own slice: each input is ``[P, ...]``; so is the output."""
        params, buffers = self._state()

        def one(p, b, *x):
            return functional_call(self._base, (p, b), x)

        return vmap(one)(params, buffers, *inputs)

    def member(self, i: int, template: nn.Module) -> nn.Module:
        """Copy ``i`` as an ordinary module (``template`` gives the architecture)."""
        params, buffers = self._state()
        m = copy.deepcopy(template)
        m.load_state_dict({**{k: v[i].detach() for k, v in params.items()}, **{k: v[i] for k, v in buffers.items()}})
        return m


__all__ = ["Population"]
