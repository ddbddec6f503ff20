"""The ankle encoder as the prototype reads it: a quantised angle, and the velocity estimated
from it.

The prototype has no velocity sensor: its velocity is the finite difference of successive
encoder angles, low-passed to tame the quantisation steps (first order, time constant tau):
    v_raw = (theta_k - theta_{k-1}) / dt,   v_k = v_{k-1} + alpha (v_raw - v_{k-1}),
    alpha = dt / (tau + dt)   (tau = 0: the bare finite difference).
The first reading after a reset gives v = 0. The environment's observation and the deployer
use these same compiled functions, so a policy sees the same signal in both places.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def velocity_alpha(control_dt_s: float, time_constant_s: float) -> float:
    """The low-pass gain for a sample period and time constant."""
    return control_dt_s / (time_constant_s + control_dt_s)


@njit(cache=True)
def quantise_angle(theta_rad: float, resolution_rad: float) -> float:
    """The angle an encoder of this resolution reports (0: exact)."""
    if resolution_rad <= 0.0:
        return theta_rad
    return math.floor(theta_rad / resolution_rad + 0.5) * resolution_rad


@njit(cache=True)
def velocity_update(
    previous_theta_rad: float, previous_velocity_rad_s: float, theta_rad: float, dt_s: float,
    alpha: float,
) -> float:
    """The next velocity estimate (rad/s) from the previous one and two successive angles."""
    raw = (theta_rad - previous_theta_rad) / dt_s
    return previous_velocity_rad_s + alpha * (raw - previous_velocity_rad_s)


class VelocityEstimator:
    """n encoders read at a fixed period: quantised angle and estimated velocity per ankle
    (for callers outside the observation builder, e.g. the deployer's controller input)."""

    def __init__(self, control_dt_s: float, resolution_deg: float, time_constant_s: float) -> None:
        self.dt_s = control_dt_s
        self.resolution_rad = math.radians(resolution_deg)
        self.alpha = velocity_alpha(control_dt_s, time_constant_s)
        self.reset(1)

    def reset(self, n: int) -> None:
        """Forget the previous readings (the next one gives velocity 0)."""
        self.theta_rad = np.full(n, np.nan)
        self.velocity_rad_s = np.zeros(n)

    def update(self, theta_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One reading per ankle: returns the quantised angles and the velocity estimates."""
        theta = np.atleast_1d(np.asarray(theta_rad, dtype=float))
        for i in range(theta.shape[0]):
            q = quantise_angle(theta[i], self.resolution_rad)
            if math.isfinite(self.theta_rad[i]):
                self.velocity_rad_s[i] = velocity_update(
                    self.theta_rad[i], self.velocity_rad_s[i], q, self.dt_s, self.alpha
                )
            else:
                self.velocity_rad_s[i] = 0.0
            self.theta_rad[i] = q
        return self.theta_rad.copy(), self.velocity_rad_s.copy()
