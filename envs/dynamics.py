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
one-way switch is resolved per sub-step (the damper acts only while the result compresses it).
Theta follows with the new velocity (symplectic Euler). All functions are numba-compiled
scalar code so that one environment and a batch of thousands share the same lines.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from envs.config import AnkleConfig

# Layout of the parameter vector handed to the compiled kernels.
P_A, P_H, P_J, P_KR, P_F0, P_STOPS_ON, P_STOP_LO, P_STOP_HI, P_K_STOP, P_C_STOP, P_DT = range(11)
N_PARAMS = 11
# Floating-point licences for the integrator: reordering and fused multiply-add, but NaN and
# infinity keep their meaning (the kernels test for them).
FAST = {"contract", "arcp", "reassoc", "nsz"}


def pack_ankle_params(ankle: AnkleConfig, step_s: float) -> np.ndarray:
    """The ankle's parameters in SI units as the flat float vector the kernels read."""
    p = np.zeros(N_PARAMS)
    p[P_A] = ankle.link_a_m
    p[P_H] = ankle.link_h_m
    p[P_J] = ankle.inertia_kg_m2
    p[P_KR] = ankle.spring_k_N_per_m
    p[P_F0] = ankle.preload_N
    p[P_STOPS_ON] = 1.0 if ankle.end_stops.enabled else 0.0
    p[P_STOP_LO] = math.radians(ankle.end_stops.plantarflexion_deg)
    p[P_STOP_HI] = math.radians(ankle.end_stops.dorsiflexion_deg)
    p[P_K_STOP] = ankle.end_stops.stiffness_Nm_per_rad
    p[P_C_STOP] = ankle.end_stops.damping_Nms_per_rad
    p[P_DT] = step_s
    return p


@njit(cache=True, fastmath=FAST)
def geometry(theta: float, a: float, h: float) -> tuple[float, float, float]:
    """Damper length L (m), compression x (m) and transmission g = dx/dtheta (m/rad)."""
    length = math.sqrt(a * a + h * h - 2.0 * a * h * math.sin(theta))
    compression = math.sqrt(a * a + h * h) - length
    transmission = a * h * math.cos(theta) / length
    return length, compression, transmission


@njit(cache=True, fastmath=FAST)
def spring_torque(theta: float, p: np.ndarray) -> float:
    """Return-spring and preload torque tau_s (N m), eq. 5."""
    _, x, g = geometry(theta, p[P_A], p[P_H])
    return -g * (p[P_KR] * x + p[P_F0])


@njit(cache=True, fastmath=FAST)
def end_stop_torque(theta: float, p: np.ndarray) -> tuple[float, float]:
    """Spring torque (N m) and damping rate (N m s/rad) of the end stop in contact, else 0."""
    if p[P_STOPS_ON] == 0.0:
        return 0.0, 0.0
    if theta < p[P_STOP_LO]:
        return p[P_K_STOP] * (p[P_STOP_LO] - theta), p[P_C_STOP]
    if theta > p[P_STOP_HI]:
        return -p[P_K_STOP] * (theta - p[P_STOP_HI]), p[P_C_STOP]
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
    theta: float, omega: float, tau_ext: float, damping_Ns_per_m: float, p: np.ndarray
) -> tuple[float, float, float, bool]:
    """Advance one integrator step; returns theta, omega, damper energy dissipated (J), contact."""
    dt = p[P_DT]
    inv_j = 1.0 / p[P_J]
    _, x, g = geometry(theta, p[P_A], p[P_H])
    tau_spring = -g * (p[P_KR] * x + p[P_F0])
    tau_stop, rate_stop = end_stop_torque(theta, p)
    accel = (tau_ext + tau_spring + tau_stop) * inv_j
    rate_stop *= inv_j
    rate_damper = damping_Ns_per_m * g * g * inv_j

    omega_free, _ = _relax(omega, accel, rate_stop, dt)
    omega_new = omega_free
    dissipated = 0.0
    if g * omega > 0.0 or g * omega_free > 0.0:
        omega_damped, mean_square = _relax(omega, accel, rate_stop + rate_damper, dt)
        if g * omega_damped > 0.0 or g * omega_free > 0.0:
            # damped compression; if it stops within the step the valve holds it at rest
            omega_new = max(omega_damped, 0.0) if g > 0.0 else min(omega_damped, 0.0)
            dissipated = damping_Ns_per_m * g * g * mean_square * dt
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
    p: np.ndarray,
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
