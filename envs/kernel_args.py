"""Calling a compiled kernel with records of arrays, without numba's per-call type dispatch.

The kernels take their arguments as NamedTuples (read by field name, so no reordering can be
misread). Numba types a NamedTuple argument in Python on every call, which costs several
microseconds: most of a single environment's step. A `BoundKernel` is bound to its records
once (`bind`, again whenever a record is replaced), looks the compiled entry point up for their
types and calls it directly; the per-call arrays (commands, actions, ids) are checked against
the kinds it was looked up for, and a different kind looks it up again.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import typeof
from numba.core.dispatcher import Dispatcher
from numba.core.typing.typeof import Purpose


class BoundKernel:
    """`kernel.bind(*records)`, then `kernel(*arrays)` calls the compiled function with the
    per-call arrays first and the bound records after them."""

    def __init__(self, dispatcher: Dispatcher) -> None:
        self.dispatcher = dispatcher
        self.bound: tuple = ()
        self._kinds: list = []
        self._entry: Callable[..., Any] | None = None

    def bind(self, *records: Any) -> None:
        """The arguments after the per-call arrays, until the next `bind`."""
        self.bound, self._entry = records, None

    def __call__(self, *arrays: np.ndarray) -> Any:
        kinds = [(a.dtype, a.ndim, a.flags.c_contiguous) for a in arrays]
        if self._entry is None or kinds != self._kinds:
            signature = tuple(typeof(a, Purpose.argument) for a in (*arrays, *self.bound))
            self.dispatcher.compile(signature)  # at once if compiled (or cached on disk)
            self._entry = self.dispatcher.get_overload(signature)
            self._kinds = kinds
        return self._entry(*arrays, *self.bound)


def reuse_record(old: tuple | None, new: tuple) -> tuple:
    """`old` if it holds the very same objects as `new` (no rebind needed), else `new`."""
    if old is not None and len(old) == len(new) and all(a is b for a, b in zip(old, new)):
        return old
    return new
