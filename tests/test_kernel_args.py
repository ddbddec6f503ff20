"""BoundKernel: records bound once (held by numba), per-call arrays checked on every call."""

import numpy as np

from envs.env_config import PhaseEstimateConfig
from envs.env_core import _reset_rows
from envs.kernel_args import BoundKernel
from envs.observation import observation_state_width


def _arrays(n: int) -> tuple[np.ndarray, ...]:
    """The reset kernel's records: observation state, clipped and saturated counts, filter memory."""
    width = observation_state_width(PhaseEstimateConfig())
    return np.ones((n, width)), np.full(n, 7, dtype=np.int64), np.full(n, 3, dtype=np.int64), np.ones(n)


def test_bound_records_are_the_callers_arrays_and_a_rebind_replaces_them():
    """The holder keeps the arrays themselves, not copies: the kernel's writes are the
    caller's; after `bind` with new arrays the kernel writes those and leaves the old ones."""
    old, new = _arrays(4), _arrays(4)
    kernel = BoundKernel(_reset_rows)
    kernel.bind(*old)
    kernel(np.array([1, 3]))
    assert old[1].tolist() == [7, 0, 7, 0] and old[3].tolist() == [1.0, 0.0, 1.0, 0.0]
    kernel.bind(*new)
    kernel(np.array([0]))
    assert new[1].tolist() == [0, 7, 7, 7] and old[1].tolist() == [7, 0, 7, 0]


def test_a_per_call_array_of_another_kind_is_looked_up_again_not_misread():
    """int32 ids, or a strided view, after int64 ones: the same rows are reset."""
    arrays = _arrays(6)
    kernel = BoundKernel(_reset_rows)
    kernel.bind(*arrays)
    kernel(np.array([0], dtype=np.int64))
    kernel(np.array([2], dtype=np.int32))
    kernel(np.array([4, 99, 5, 99], dtype=np.int64)[::2])
    assert arrays[1].tolist() == [0, 7, 0, 7, 0, 0]
