"""fwflock.compiling: compiled functions guarded on their tensors only, each instance on its own."""

import torch

from fwflock.compiling import compile_static


def _scaler(c: float):
    def scale(x: torch.Tensor) -> torch.Tensor:
        return x * c  # c is a closure constant, which compile_static does not guard

    return compile_static(scale)


def test_instances_of_one_function_do_not_share_compiled_code():
    two, three = _scaler(2.0), _scaler(3.0)
    x = torch.ones(3)
    assert torch.equal(two(x), torch.full((3,), 2.0))
    assert torch.equal(three(x), torch.full((3,), 3.0))  # a shared cache entry would return 2s


def test_tensor_shapes_are_still_guarded():
    f = _scaler(2.0)
    assert torch.equal(f(torch.ones(3)), torch.full((3,), 2.0))
    assert torch.equal(f(torch.ones(2, 4)), torch.full((2, 4), 2.0))  # recompiles for the new shape


def test_bound_methods_keep_their_instance():
    class Box:
        def __init__(self, k: float) -> None:
            self.k = k
            self.f = compile_static(self._f)

        def _f(self, x: torch.Tensor) -> torch.Tensor:
            return x + self.k

    a, b = Box(1.0), Box(5.0)
    x = torch.zeros(2)
    assert torch.equal(a.f(x), torch.ones(2)) and torch.equal(b.f(x), torch.full((2,), 5.0))
