"""The damper's servo: the action <-> servo angle <-> valve angle mapping, and the servo as an
actuator (command latency, then a slew-rate limit).

One home for the mapping, compiled with numba and taking scalars or arrays, so the environment
kernel, the policy controller (compare, bundles) and the deployer apply the same lines:
    action a in [-1, 1]     -> servo s = servo_min + (a + 1) * travel / 2
    servo s (deg)           -> valve phi = (s - servo_min) * gear_ratio   (120 deg -> 270 deg)

A KST X06-class micro servo refreshed at 50 Hz cannot follow a command instantly: a command
takes effect `latency_steps` control steps after it is issued and the horn then moves at most
`max_step_deg` per control step.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def servo_deg_from_action(
    action: float | np.ndarray, servo_min_deg: float, half_travel_deg: float
) -> float | np.ndarray:
    """Servo angle (deg) of an action in [-1, 1] (the caller clips the action)."""
    return servo_min_deg + (action + 1.0) * half_travel_deg


@njit(cache=True)
def action_from_servo_deg(
    servo_deg: float | np.ndarray, servo_min_deg: float, half_travel_deg: float
) -> float | np.ndarray:
    """The action in [-1, 1] that commands a servo angle (inverse of `servo_deg_from_action`)."""
    return (servo_deg - servo_min_deg) / half_travel_deg - 1.0


@njit(cache=True)
def valve_deg_from_servo(
    servo_deg: float | np.ndarray, servo_min_deg: float, gear_ratio: float
) -> float | np.ndarray:
    """Valve angle (deg) a servo angle produces through the gear."""
    return (servo_deg - servo_min_deg) * gear_ratio


@njit(cache=True)
def servo_deg_for_valve(
    valve_deg: float | np.ndarray, servo_min_deg: float, servo_max_deg: float, gear_ratio: float
) -> float | np.ndarray:
    """Servo angle (deg) that sets a valve angle, clipped to the servo's travel."""
    return np.minimum(np.maximum(valve_deg / gear_ratio + servo_min_deg, servo_min_deg), servo_max_deg)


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
