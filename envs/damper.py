"""The adjustable hydraulic damper: the damping law b(phi), its inverse, and the servo-to-valve gear.

b(phi) = A exp(k phi) + c (paper eq. 9) spans about 385..74,000 N s/m over phi = 0..270 deg.
`damping_law_Ns_per_m` is the one place this law is written: the simulator's compiled kernel,
the bench-data fit (`envs.damper_fit`) and `Damper` all call it. It is compiled with numba and
takes scalars or arrays, so compiled and plain Python callers share the same lines.
The gear between servo and valve lives in `envs.servo`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from envs.env_config import DamperConfig, ServoConfig
from envs.servo import servo_deg_for_valve, valve_deg_from_servo


@njit(cache=True)
def damping_law_Ns_per_m(
    damper_deg: float | np.ndarray, fit_A_Ns_per_m: float, fit_k_per_deg: float, fit_c_Ns_per_m: float
) -> float | np.ndarray:
    """b(phi) = A exp(k phi) + c in N s/m for a valve angle phi in degrees (scalar or array)."""
    return fit_A_Ns_per_m * np.exp(fit_k_per_deg * damper_deg) + fit_c_Ns_per_m


@njit(cache=True)
def valve_deg_for_damping(
    damping_Ns_per_m: float | np.ndarray, fit_A_Ns_per_m: float, fit_k_per_deg: float,
    fit_c_Ns_per_m: float, adjustment_max_deg: float,
) -> float | np.ndarray:
    """Inverse of the law: the valve angle giving a damping coefficient, clipped to the range."""
    excess = np.maximum(damping_Ns_per_m - fit_c_Ns_per_m, 1e-12)
    phi = np.log(excess / fit_A_Ns_per_m) / fit_k_per_deg
    return np.minimum(np.maximum(phi, 0.0), adjustment_max_deg)


class Damper:
    """The configured damper and its servo gear, for callers working in valve degrees
    (controllers, the deployer's safe setting, the fit's plots)."""

    def __init__(self, damper: DamperConfig, servo: ServoConfig) -> None:
        self.fit_A_Ns_per_m = damper.fit_A_Ns_per_m
        self.fit_k_per_deg = damper.fit_k_per_deg
        self.fit_c_Ns_per_m = damper.fit_c_Ns_per_m
        self.adjustment_max_deg = damper.adjustment_max_deg
        self.servo_min_deg = servo.min_deg
        self.servo_max_deg = servo.max_deg
        self.gear_ratio = servo.gear_ratio

    def damping_Ns_per_m(self, damper_deg: ArrayLike) -> NDArray[np.float64]:
        """b(phi) in N s/m for a valve adjustment angle in degrees."""
        phi = np.asarray(damper_deg, dtype=float)
        b = damping_law_Ns_per_m(phi.ravel(), self.fit_A_Ns_per_m, self.fit_k_per_deg, self.fit_c_Ns_per_m)
        return b.reshape(phi.shape)

    def damper_deg_for(self, damping_Ns_per_m: ArrayLike) -> NDArray[np.float64]:
        """Inverse of the fit: the valve angle giving a damping coefficient (clipped to range)."""
        b = np.asarray(damping_Ns_per_m, dtype=float)
        phi = valve_deg_for_damping(
            b.ravel(), self.fit_A_Ns_per_m, self.fit_k_per_deg, self.fit_c_Ns_per_m,
            self.adjustment_max_deg,
        )
        return phi.reshape(b.shape)

    def damper_deg_from_servo(self, servo_deg: ArrayLike) -> NDArray[np.float64]:
        """Valve angle produced by a servo angle through the gear."""
        s = np.asarray(servo_deg, dtype=float)
        return valve_deg_from_servo(s.ravel(), self.servo_min_deg, self.gear_ratio).reshape(s.shape)

    def servo_deg_for_damper(self, damper_deg: ArrayLike) -> NDArray[np.float64]:
        """Servo angle that sets a valve angle (clipped to the servo's travel)."""
        phi = np.asarray(damper_deg, dtype=float)
        s = servo_deg_for_valve(phi.ravel(), self.servo_min_deg, self.servo_max_deg, self.gear_ratio)
        return s.reshape(phi.shape)
