"""torch's optimisers in eager mode, without importing torch._dynamo.

The heads' L-BFGS is built from ``torch.optim.Optimizer``, whose ``add_param_group``,
``zero_grad``, ``state_dict`` and ``load_state_dict`` carry torch's private lazy
``_disable_dynamo`` decorator: on its first call it imports torch._dynamo (with sympy, triton and
torch.distributed, about 2 s of a process's start on this machine, 15% of a smoke run) only to
wrap the method so that ``torch.compile`` does not trace it. Nothing here compiles, so the wrap
would change nothing: :func:`without_dynamo` stores each method as its own wrap, the place where
the decorator caches the wrap it makes. The optimiser's arithmetic is untouched, so a fit is the
same to the bit.

Should a later torch build the wrap another way, no method matches and the first optimiser imports
torch._dynamo as before: slower, never different.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import torch

_CACHE = "__dynamo_disable"  # where torch._compile._disable_dynamo caches its wrap of a function


def _probe() -> None:
    """A function to wrap, only to learn what torch's lazy decorator's code looks like."""


def _lazy_wraps() -> list[Callable[..., Any]]:
    """The functions that torch.optim.Optimizer's methods wrap with the lazy decorator."""
    disable = getattr(getattr(torch, "_compile", None), "_disable_dynamo", None)
    if disable is None:
        return []
    code = getattr(disable(_probe), "__code__", None)
    found = []
    for method in vars(torch.optim.Optimizer).values():
        inner = getattr(method, "__wrapped__", None)
        if code is not None and getattr(method, "__code__", None) is code and callable(inner):
            found.append(inner)
    return found


@functools.cache
def without_dynamo() -> int:
    """Let torch.optim's optimisers run without importing torch._dynamo (see the module), once per
    process; the number of methods it took care of (4 with torch 2.14), 0 where none matched."""
    wraps = _lazy_wraps()
    for inner in wraps:
        if getattr(inner, _CACHE, None) is None:
            setattr(inner, _CACHE, inner)
    return len(wraps)
