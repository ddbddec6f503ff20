"""Reduced-order ankle dynamics (paper eqs. 1-8) and their integrator.

Two rigid links AB = a and BC = h meet at the ankle B; the damper and its return spring act
along AC. With ankle angle theta (dorsiflexion positive):

    L  = sqrt(a^2 + h^2 - 2 a h sin(theta))      damper length            (1)
    L0 = sqrt(a^2 + h^2)                         length at theta = 0      (2)
    x  = L0 - L                                  compression              (3)
    g  = a h cos(theta) / L  (= dx/dtheta)       transmission factor      (4)
    tau_s = -g (k_r x + F0)                      spring and preload       (5)
    tau_d = -b g^2 theta_dot if x_dot > 0 else 0 one-way damping          (6)
    J theta_ddot = tau_A(t) + tau_s + tau_d (+ end-stop torque)           (7, 8)

Integrator: the damping time constant J / (b g^2) falls to tens of microseconds at the top of
the damper's range, so an explicit step at a millisecond would blow up. Each sub-step solves
the velocity equation exactly with the other torques frozen (an exponential integrator):
omega' = alpha - lambda omega has the closed form used in `_relax`, which is stable for any
lambda and reduces to the quasi-static velocity alpha / lambda when damping dominates. The
one-way switch is resolved per sub-step (the damper acts only while the result compresses it,
and in a sub-step that turns from extension into compression only after the turn).
Theta follows with the new velocity (symplectic Euler). All functions are numba-compiled
scalar code so that one environment and a batch of thousands share the same lines.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.env_config import AnkleConfig

# Floating-point licences for the integrator: reordering and fused multiply-add, but NaN and
# infinity keep their meaning (the kernels test for them).
FAST = {"contract", "arcp", "reassoc", "nsz"}


class AnkleParams(NamedTuple):
    """The ankle's parameters in SI units as the compiled kernels read them (by name: numba
    passes a NamedTuple of floats by value, so no field order can be misread)."""

    link_a_m: float
    link_h_m: float
    inertia_kg_m2: float
    spring_k_N_per_m: float
    preload_N: float
    end_stops_on: bool
    stop_lo_rad: float  # plantarflexion stop
    stop_hi_rad: float  # dorsiflexion stop
    stop_k_Nm_per_rad: float
    stop_c_Nms_per_rad: float
    step_s: float  # integrator sub-step


def pack_ankle_params(ankle: AnkleConfig, step_s: float) -> AnkleParams:
    """The ankle's configuration as the kernels' parameter record."""
    stops = ankle.end_stops
    return AnkleParams(
        link_a_m=float(ankle.link_a_m),
        link_h_m=float(ankle.link_h_m),
        inertia_kg_m2=float(ankle.inertia_kg_m2),
        spring_k_N_per_m=float(ankle.spring_k_N_per_m),
        preload_N=float(ankle.preload_N),
        end_stops_on=bool(stops.enabled),
        stop_lo_rad=math.radians(stops.plantarflexion_deg),
        stop_hi_rad=math.radians(stops.dorsiflexion_deg),
        stop_k_Nm_per_rad=float(stops.stiffness_Nm_per_rad),
        stop_c_Nms_per_rad=float(stops.damping_Nms_per_rad),
        step_s=float(step_s),
    )


@njit(cache=True, fastmath=FAST)
def geometry(theta: float, a: float, h: float) -> tuple[float, float, float]:
    """Damper length L (m), compression x (m) and transmission g = dx/dtheta (m/rad)."""
    length = math.sqrt(a * a + h * h - 2.0 * a * h * math.sin(theta))
    compression = math.sqrt(a * a + h * h) - length
    transmission = a * h * math.cos(theta) / length
    return length, compression, transmission


@njit(cache=True, fastmath=FAST)
def spring_torque(theta: float, p: AnkleParams) -> float:
    """Return-spring and preload torque tau_s (N m), eq. 5."""
    _, x, g = geometry(theta, p.link_a_m, p.link_h_m)
    return -g * (p.spring_k_N_per_m * x + p.preload_N)


@njit(cache=True, fastmath=FAST)
def end_stop_torque(theta: float, p: AnkleParams) -> tuple[float, float]:
    """Spring torque (N m) and damping rate (N m s/rad) of the end stop in contact, else 0."""
    if not p.end_stops_on:
        return 0.0, 0.0
    if theta < p.stop_lo_rad:
        return p.stop_k_Nm_per_rad * (p.stop_lo_rad - theta), p.stop_c_Nms_per_rad
    if theta > p.stop_hi_rad:
        return -p.stop_k_Nm_per_rad * (theta - p.stop_hi_rad), p.stop_c_Nms_per_rad
    return 0.0, 0.0


@njit(cache=True, fastmath=FAST)
def _relax(omega: float, accel: float, rate: float, dt: float) -> tuple[float, float]:
    """Exact omega(dt) of omega' = accel - rate * omega (rate >= 0), stable for any rate, and
    the time average of omega(t)^2 over the step (for the energy the damping dissipates)."""
    z = rate * dt
    if z < 1e-12:
        mean_square = omega * omega + omega * accel * dt + accel * accel * dt * dt / 3.0
        return omega + accel * dt, mean_square
    # one expm1 gives everything: 1 - e^-z = e1, 1 - e^-2z = e1 (2 - e1)
    e1 = -math.expm1(-z)
    terminal = accel / rate
    start = omega - terminal
    mean_square = (
        terminal * terminal + 2.0 * terminal * start * e1 / z + start * start * e1 * (2.0 - e1) / (2.0 * z)
    )
    return terminal + start * (1.0 - e1), mean_square


@njit(cache=True, fastmath=FAST)
def substep(
    theta: float, omega: float, tau_ext: float, damping_Ns_per_m: float, p: AnkleParams
) -> tuple[float, float, float, bool]:
    """Advance one integrator step; returns theta, omega, damper energy dissipated (J), contact."""
    dt = p.step_s
    inv_j = 1.0 / p.inertia_kg_m2
    _, x, g = geometry(theta, p.link_a_m, p.link_h_m)
    tau_spring = -g * (p.spring_k_N_per_m * x + p.preload_N)
    tau_stop, rate_stop = end_stop_torque(theta, p)
    accel = (tau_ext + tau_spring + tau_stop) * inv_j
    rate_stop *= inv_j
    rate_damper = damping_Ns_per_m * g * g * inv_j

    omega_free, _ = _relax(omega, accel, rate_stop, dt)
    omega_new = omega_free
    dissipated = 0.0
    if g * omega > 0.0 or g * omega_free > 0.0:
        start, span = omega, dt
        if g * omega <= 0.0:
            # out of extension into compression within the step: the one-way damper engages only
            # from the reversal on (free until then, the velocity taken as linear in time)
            start, span = 0.0, dt * omega_free / (omega_free - omega)
        omega_damped, mean_square = _relax(start, accel, rate_stop + rate_damper, span)
        if g * omega_damped > 0.0 or g * omega_free > 0.0:
            # damped compression; if it stops within the step the valve holds it at rest
            omega_new = max(omega_damped, 0.0) if g > 0.0 else min(omega_damped, 0.0)
            dissipated = damping_Ns_per_m * g * g * mean_square * span
        # else: the ankle reverses into extension, where the one-way damper is free
    theta_new = theta + omega_new * dt
    return theta_new, omega_new, dissipated, tau_stop != 0.0


@njit(cache=True, fastmath=FAST)
def integrate_interval(
    theta: float,
    omega: float,
    tau_ext_Nm: np.ndarray,
    offset: int,
    n_sub: int,
    damping_Ns_per_m: float,
    p: AnkleParams,
) -> tuple[float, float, float, bool]:
    """Run n_sub sub-steps with tau_ext_Nm[offset:offset + n_sub]; damping held constant.

    Returns the final theta, omega, the energy the damper dissipated (J), and whether the
    joint was on an end stop at any sub-step.
    """
    dissipated = 0.0
    touched = False
    for j in range(n_sub):
        theta, omega, e, contact = substep(
            theta, omega, tau_ext_Nm[offset + j], damping_Ns_per_m, p
        )
        dissipated += e
        touched = touched or contact
    return theta, omega, dissipated, touched
