"""Compiled kernels: the one place that configures Numba for the controller's per-step algebra.

The step's arithmetic is on arrays of a few dozen entries (25 stages of 2×2 pitch models, a
10-joint mass matrix), where NumPy spends more time dispatching each operation (1-3 µs apiece on
a 2-core EPYC) than computing it. The hot loops of the step are therefore written once as plain
loops over stages and compiled by Numba (``njit``), beside the equation they implement.

- Each kernel has its signature, so it is compiled when its module is imported, never in the middle
  of a control step; ``cache=True`` keeps the machine code next to the sources (``__pycache__``),
  so only the first import on a machine compiles (about half a minute for all), later ones load it;
  where nothing can be written (a read-only install and no writable HOME) each import compiles.
- ``error_model="numpy"``: a division by zero gives ±inf / nan as NumPy does (a diverging
  prediction without the stability constraint is detected downstream, never raised).
- no ``fastmath``: the IEEE semantics of the NumPy code the kernels replace.
- ``nogil=True``: a caller's other threads run while a kernel does.

``NUMBA_DISABLE_JIT=1`` runs the same functions as Python (for a debugger or coverage; with
Python's arithmetic then: a division by zero raises).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(signature: str) -> Callable[[F], F]:
    """Compiles the decorated function for ``signature`` with the project's settings.

    ``signature`` is Numba's, e.g. ``"void(f8[:], f8)"``. Each kernel is compiled twice: for
    C-contiguous arrays (the usual case, about twice as fast in the inner loops) and for any
    layout (views), which Numba picks when an argument is not contiguous.
    """

    def compile_(function: F) -> F:
        contiguous = _ARRAY_END.sub(r"\1::1]", signature)
        try:
            return numba.njit([contiguous, signature], cache=True, error_model="numpy", nogil=True)(function)  # type: ignore[return-value]
        except RuntimeError as e:  # no writable cache (a read-only install, no writable HOME): compile each run
            if "cannot cache" not in str(e):
                raise
            return numba.njit([contiguous, signature], cache=False, error_model="numpy", nogil=True)(function)  # type: ignore[return-value]

    return compile_


_ARRAY_END = re.compile(r"(\[[:, ]*):\]")  # the last axis of an array type: "f8[:, :]" -> "f8[:, ::1]"
