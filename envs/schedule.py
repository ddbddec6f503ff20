"""The feedforward schedule and what an action commands.

`schedule_servo_deg`: each point of the schedule sets the servo from its gait % until the next
point; before the first point the last point's setting still holds (the schedule wraps around
the cycle), and so it does for an unknown phase (NaN, before the first sensed heel strike).

`command_from_action`: the one mapping from a policy's action to the servo command, used by
the environment kernel and by the policy controller (compare, bundles, deploy):
    absolute  servo = servo_min + (a + 1) * travel / 2
    residual  servo = schedule(sensed phase) + a * residual_range_deg   (action 0: the baseline)
    earned    residual with `authority` (AuthorityConfig): the correction times the authority
              the last sensed stride's tracking error earned (`residual_authority`)
    either    servo = schedule(sensed phase)   from schedule_alone_from_pct to the next strike
then clamped to the servo's travel and, if configured, low-passed:
    command = last + alpha * (servo - last),  alpha = dt / (filter_time_constant_s + dt).
With `filter_input: residual` the low-pass smooths the correction instead, before the clamp:
    correction = last_correction + alpha * (a * residual_range_deg - last_correction)
    servo = clamp(schedule(sensed phase) + correction)
and the filter remembers the correction the clamp let through (so it cannot wind up against
the travel's ends), 0 while the schedule commands alone. The schedule's steps then reach the
servo as they do under feedforward:sensed; a command filter would lag each of them.
All compiled with numba.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.env_config import ActionConfig, FeedforwardConfig, ServoConfig
from envs.kernel_args import BoundRecords
from envs.observation import O_LAST_ERR_RMS, O_PHASE
from envs.phase import PH_STRIKES
from envs.servo import servo_deg_for_valve, servo_deg_from_action


class ActionParams(NamedTuple):
    """What an action means, as the compiled code reads it (built by `action_params`)."""

    residual: bool
    residual_range_deg: float
    servo_min_deg: float
    servo_max_deg: float
    half_travel_deg: float
    schedule_alone_from_pct: float  # sensed gait % from which the action is ignored (100: never)
    filter_alpha: float  # 1: no filter
    filter_residual: bool  # the filter smooths the correction, not the command
    schedule_pct: np.ndarray  # the feedforward schedule's points (gait %, increasing)
    schedule_servo_deg: np.ndarray  # and the servo angle each asks for
    authority_from_error_deg: float  # NaN: no authority gate (the correction always counts whole)
    authority_full_error_deg: float
    authority_before_first_stride: float


def schedule_servo_points(schedule: FeedforwardConfig, servo: ServoConfig) -> tuple[np.ndarray, np.ndarray]:
    """The schedule's gait % and the servo angle of each point's valve setting."""
    pct = np.array([p.gait_pct for p in schedule.points], dtype=float)
    valve = np.array([p.damper_deg for p in schedule.points], dtype=float)
    return pct, servo_deg_for_valve(valve, servo.min_deg, servo.max_deg, servo.gear_ratio)


def command_filter_alpha(filter_time_constant_s: float, control_dt_s: float) -> float:
    """The filter's step fraction, on the command or the correction (1: no filter; see
    module docstring)."""
    tau = filter_time_constant_s
    return 1.0 if tau == 0.0 else control_dt_s / (tau + control_dt_s)


def action_params(
    action: ActionConfig, servo: ServoConfig, schedule: FeedforwardConfig, control_dt_s: float
) -> ActionParams:
    """The action configuration, the servo and the schedule as the kernel's record."""
    pct, servo_deg = schedule_servo_points(schedule, servo)
    gate = action.authority
    return ActionParams(
        residual=action.mode == "residual",
        residual_range_deg=float(action.residual_range_deg),
        servo_min_deg=float(servo.min_deg),
        servo_max_deg=float(servo.max_deg),
        half_travel_deg=0.5 * float(servo.travel_deg),
        schedule_alone_from_pct=float(action.schedule_alone_from_pct),
        filter_alpha=command_filter_alpha(action.filter_time_constant_s, control_dt_s),
        filter_residual=action.filter_input == "residual",
        schedule_pct=pct,
        schedule_servo_deg=servo_deg,
        authority_from_error_deg=math.nan if gate is None else float(gate.from_error_deg),
        authority_full_error_deg=math.nan if gate is None else float(gate.full_error_deg),
        authority_before_first_stride=1.0 if gate is None else float(gate.before_first_stride),
    )


@njit(cache=True)
def residual_authority(obs_row: np.ndarray, p: ActionParams) -> float:
    """The share of the asked correction that counts (1 without a gate; AuthorityConfig),
    earned from the last whole sensed stride's RMS tracking error over its sensed 10-55 %, as
    one ankle's observation-state row (envs.observation) holds it."""
    if not math.isfinite(p.authority_from_error_deg):
        return 1.0
    # the first whole stride (strikes 1 to 2) was phased on the configured initial stride time,
    # so its error says little about the wearer: trust the error from the second one on
    if obs_row[O_PHASE + PH_STRIKES] < 3.0:
        return p.authority_before_first_stride
    error_deg = math.degrees(obs_row[O_LAST_ERR_RMS])
    span = p.authority_full_error_deg - p.authority_from_error_deg
    return min(max((error_deg - p.authority_from_error_deg) / span, 0.0), 1.0)


@njit(cache=True)
def schedule_servo_deg(pct_points: np.ndarray, servo_points: np.ndarray, phase_pct: float) -> float:
    """The servo angle the schedule asks for at a gait % (see module docstring)."""
    if not math.isfinite(phase_pct):
        return servo_points[-1]
    k = -1
    for j in range(pct_points.shape[0]):
        if pct_points[j] <= phase_pct:
            k = j
        else:
            break
    return servo_points[k]  # k = -1 picks the last point


@njit(cache=True)
def schedule_alone(phase_pct: float, p: ActionParams) -> bool:
    """Whether the schedule commands alone at this sensed phase (the action ignored); before
    the first sensed heel strike (NaN) the action acts."""
    return phase_pct >= p.schedule_alone_from_pct


@njit(cache=True)
def authorities(obs_state: np.ndarray, p: ActionParams) -> np.ndarray:
    """`residual_authority` of each of n ankles (rows of their observation state)."""
    out = np.empty(obs_state.shape[0])
    for i in range(obs_state.shape[0]):
        out[i] = residual_authority(obs_state[i], p)
    return out


@njit(cache=True)
def command_from_action(
    action: float, phase_pct: float, last_command_deg: float, last_correction_deg: float,
    authority: float, p: ActionParams,
) -> tuple[float, float, bool]:
    """The servo command (deg) for an action in [-1, 1] (see module docstring) under the
    residual's `authority` (0..1; 1 without a gate); the correction the residual filter
    remembers for the next step (deg; 0 without it); and whether a residual command had to be
    clamped to the servo's travel (the caller counts it)."""
    saturated = False
    correction_deg = 0.0
    if schedule_alone(phase_pct, p):
        command = schedule_servo_deg(p.schedule_pct, p.schedule_servo_deg, phase_pct)
    elif p.residual:
        base = schedule_servo_deg(p.schedule_pct, p.schedule_servo_deg, phase_pct)
        asked = authority * action * p.residual_range_deg
        if p.filter_residual and p.filter_alpha < 1.0:
            asked = last_correction_deg + p.filter_alpha * (asked - last_correction_deg)
        wanted = base + asked
        command = min(max(wanted, p.servo_min_deg), p.servo_max_deg)
        saturated = command != wanted
        if p.filter_residual:
            correction_deg = command - base
    else:
        command = servo_deg_from_action(action, p.servo_min_deg, p.half_travel_deg)
    if p.filter_alpha < 1.0 and not p.filter_residual:
        command = last_command_deg + p.filter_alpha * (command - last_command_deg)
    return command, correction_deg, saturated


@njit(cache=True)
def schedule_servo_rows(
    pct_points: np.ndarray, servo_points: np.ndarray, phase_pct: np.ndarray
) -> np.ndarray:
    """`schedule_servo_deg` for each of n phases."""
    out = np.empty(phase_pct.shape[0])
    for i in range(phase_pct.shape[0]):
        out[i] = schedule_servo_deg(pct_points, servo_points, phase_pct[i])
    return out


@njit(cache=True)
def commands_from_actions(
    actions: np.ndarray, phase_pct: np.ndarray, last_command_deg: np.ndarray,
    last_correction_deg: np.ndarray, authority: np.ndarray, bound: BoundRecords,
) -> tuple[np.ndarray, np.ndarray]:
    """`command_from_action` for each of n ankles (the policy controller's batch) under each
    one's authority: commands and the residual filter's corrections. Clamped residual
    commands are not counted here (the environment counts its own; on the prototype the
    safety layer clamps again to its own limits and counts those). `bound`: ActionParams
    (a `BoundKernel` binds it)."""
    (p,) = bound.records
    commands = np.empty(actions.shape[0])
    corrections = np.empty(actions.shape[0])
    for i in range(actions.shape[0]):
        commands[i], corrections[i], _ = command_from_action(
            actions[i], phase_pct[i], last_command_deg[i], last_correction_deg[i], authority[i], p
        )
    return commands, corrections
