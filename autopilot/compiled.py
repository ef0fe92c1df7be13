"""Compiled numeric kernels: the tight loops of the IMU-rate path, run as machine code.

A kernel is a small pure function on floats, tuples and arrays, written in the subset of
Python that numba compiles (``nopython`` mode), and kept beside the class that calls it.
:func:`kernel` compiles it on its first call (cached on disk, so later processes load it)
with IEEE semantics: no fast-math, so no reassociation and no fused multiply-adds, and
Python's error model (a division by zero raises ``ZeroDivisionError``). The compiled code
therefore does the same float operations in the same order as the interpreter would, and
gives the same bits; ``tests/autopilot/test_compiled.py`` checks each kernel against its
own source run by the interpreter (``kernel.py_func``).

Where numba cannot be installed, :func:`kernel` returns the function unchanged, and the
same source runs interpreted (slower, with the same results).

Calling a kernel from Python costs a fraction of a microsecond (its dispatcher checks the
argument types), about what a small Python function costs: a kernel pays where it replaces
many operations, not one.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import TypeVar, cast

F = TypeVar("F", bound=Callable[..., object])

NUMBA = importlib.util.find_spec("numba") is not None
"""Whether numba is installed, so that :func:`kernel` compiles."""


def kernel(function: F) -> F:
    """Compile ``function`` as a numba kernel (see the module), or return it as it is
    where numba is missing."""
    if not NUMBA:  # pragma: no cover - numba ships wheels for the supported platforms
        return function
    import numba

    return cast(F, numba.njit(cache=True, fastmath=False, error_model="python")(function))


def interpreted(function: Callable[..., object]) -> Callable[..., object]:
    """The Python source of a kernel, as the interpreter runs it (the kernel itself where
    numba is missing): what the tests compare a kernel with."""
    source: Callable[..., object] = getattr(function, "py_func", function)
    return source
