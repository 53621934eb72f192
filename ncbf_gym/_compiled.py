"""Direct calls of compiled kernels, for callers that have already checked their types."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

__all__ = ["entry_point"]


def entry_point(kernel: Any, *args: Any) -> Callable[..., Any]:
    """The compiled function of ``kernel`` for the types of ``args``, without dispatch.

    A numba dispatcher types every argument on every call; with function and tuple
    arguments that costs microseconds. The entry point of the compiled overload takes
    arguments of exactly those types (floats, arrays of the same dtype and layout, the
    same functions) and skips it. ``kernel`` is compiled for ``args`` if it is not yet.

    Args:
        kernel: A ``numba.njit`` dispatcher.
        *args: Example arguments of the types the caller will pass.
    """
    sig = tuple(numba.typeof(a) for a in args)
    kernel.compile(sig)
    return kernel.overloads[sig].entry_point
