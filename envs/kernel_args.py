"""Calling a compiled kernel with records of arrays, without numba's per-call unboxing of them.

The kernels read their configuration and arrays from NamedTuples (by field name, so no
reordering can be misread). Passed from Python, a NamedTuple is typed and unboxed field by
field on every call: each array gets a fresh reference-counted wrapper, made and freed per
call. For a single environment that was most of a step (~18 k of its ~26 k instructions in
the kernel call). A `BoundKernel` is bound to its records once (`bind`, again whenever a record
is replaced): they are unboxed once into a `BoundRecords`, which numba holds and a call
unboxes as one pointer. The kernel takes the per-call arrays, then that `BoundRecords`, and
unpacks `bound.records`. The compiled entry point is looked up once for the per-call arrays'
kinds; a different kind looks it up again.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit, typeof, types
from numba._dispatcher import compute_fingerprint  # numba's own per-call type key
from numba.core.dispatcher import Dispatcher
from numba.core.typing.typeof import Purpose
from numba.experimental import structref


@structref.register
class BoundRecordsType(types.StructRef):
    """numba's type of a `BoundRecords`: one field, the tuple of records."""

    def preprocess_fields(self, fields: tuple) -> tuple:
        return tuple((name, types.unliteral(kind)) for name, kind in fields)


class BoundRecords(structref.StructRefProxy):
    """A tuple of kernel records (`records`) held by numba; made by `hold_records`."""


structref.define_proxy(BoundRecords, BoundRecordsType, ["records"])


@njit(cache=True)
def hold_records(records: tuple) -> BoundRecords:
    """The records unboxed once, into the holder the kernels take (compiled and cached once
    per kind of record tuple, unlike the proxy's own constructor)."""
    return BoundRecords(records)


class BoundKernel:
    """`kernel.bind(*records)`, then `kernel(*arrays)` calls the compiled function with the
    per-call arrays first and the bound records (as one `BoundRecords`) after them."""

    def __init__(self, dispatcher: Dispatcher) -> None:
        self.dispatcher = dispatcher
        self.bound: tuple = ()
        self._held: BoundRecords | None = None
        self._kinds: tuple = ()
        self._entry: Callable[..., Any] | None = None

    def bind(self, *records: Any) -> None:
        """The records the kernel reads after the per-call arrays, until the next `bind`."""
        self.bound, self._held, self._entry = records, hold_records(records), None

    def __call__(self, *arrays: np.ndarray) -> Any:
        kinds = tuple(map(compute_fingerprint, arrays))  # dtype, ndim, layout, writeable
        if self._entry is None or kinds != self._kinds:
            signature = tuple(typeof(a, Purpose.argument) for a in (*arrays, self._held))
            self.dispatcher.compile(signature)  # at once if compiled (or cached on disk)
            self._entry = self.dispatcher.get_overload(signature)
            self._kinds = kinds
        return self._entry(*arrays, self._held)


def reuse_record(old: tuple | None, new: tuple) -> tuple:
    """`old` if it holds the very same objects as `new` (no rebind needed), else `new`."""
    if old is not None and len(old) == len(new) and all(a is b for a, b in zip(old, new)):
        return old
    return new
