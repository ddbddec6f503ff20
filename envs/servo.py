"""The damper's servo as an actuator: command latency (a delay line) then a slew-rate limit.

A KST X06-class micro servo refreshed at 50 Hz cannot follow a command instantly: a command
takes effect `latency_steps` control steps after it is issued and the horn then moves at most
`max_step_deg` per control step. Compiled scalar code shared by every simulator.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def servo_advance(
    delay_line_deg: np.ndarray,
    latency_steps: int,
    command_deg: float,
    position_deg: float,
    max_step_deg: float,
    min_deg: float,
    max_deg: float,
) -> float:
    """Push a command into the delay line and move the horn toward the command now due.

    delay_line_deg[0] is the newest command; entry `latency_steps` is the one taking effect.
    Returns the new horn position (deg), always inside [min_deg, max_deg].
    """
    for q in range(delay_line_deg.shape[0] - 1, 0, -1):
        delay_line_deg[q] = delay_line_deg[q - 1]
    delay_line_deg[0] = command_deg
    target = min(max(delay_line_deg[latency_steps], min_deg), max_deg)
    move = min(max(target - position_deg, -max_step_deg), max_step_deg)
    return position_deg + move
