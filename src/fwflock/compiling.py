"""``torch.compile`` for the fixed-shape hot paths (env step, acting, replay write, the fused update).

Every call of a compiled function first evaluates its Dynamo guards. For the functions here that
is hundreds of checks: on each module attribute, parameter name and layer size the closure can
reach. The training loop calls five such functions per step; dropping those checks saved 0-9% of
a training step at P = 1 in two runs of ``benchmarks/train_speed.py --ablation`` (within the noise
at P = 4).

:func:`compile_static` keeps only the guards that can change between two calls of one instance:
the tensor arguments' shapes, strides, dtypes and devices, and the global state (grad mode,
autocast). It drops the guards on everything the function closes over. That is sound because

- each call of :func:`compile_static` compiles a private copy of the function's code object, so
  its compiled code is never shared with another instance (another env, learner or replay buffer
  with other constants and modules);
- the functions compiled here take only tensors (or tuples of tensors) as arguments; Python values
  are fixed in their closures when the instance is built, and the instances never change them.
"""

from __future__ import annotations

import inspect
import types
from collections.abc import Callable
from typing import Any

import torch

FILTER_GUARDS = True
"""Drop the guards as described above. False keeps all of Dynamo's guards (for the benchmark's ablation)."""


def private_copy(fn: Callable) -> Callable:
    """``fn`` with a code object of its own, so that Dynamo's cache for it is its own too."""
    if inspect.ismethod(fn):
        return types.MethodType(private_copy(fn.__func__), fn.__self__)
    new = types.FunctionType(fn.__code__.replace(), fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
    new.__kwdefaults__ = fn.__kwdefaults__
    new.__qualname__ = fn.__qualname__
    new.__doc__ = fn.__doc__
    return new


def compile_static(fn: Callable, cpp_wrapper: bool = False, fullgraph: bool = False) -> Callable:
    """``torch.compile(fn, dynamic=False)`` guarded on its tensor arguments and global state only.

    Args:
        fn: a function or bound method whose arguments are tensors or tuples of tensors.
        cpp_wrapper: run the compiled graph from Inductor's C++ wrapper, with no Python between its
            kernels (worth it for large graphs).
        fullgraph: fail instead of falling back to Python on a graph break.
    """
    options: dict[str, Any] = {"guard_filter_fn": torch.compiler.keep_portable_guards_unsafe} if FILTER_GUARDS else {}
    if cpp_wrapper:
        options["cpp_wrapper"] = True
    return torch.compile(private_copy(fn), dynamic=False, fullgraph=fullgraph, options=options)
