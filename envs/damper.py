"""The adjustable hydraulic damper: damping fit b(phi), its inverse, and the servo-to-valve gear.

b(phi) = A exp(k phi) + c (paper eq. 9) spans about 385..74,000 N s/m over phi = 0..270 deg.
The servo turns the valve through a gear: servo angle s in [-travel/2, +travel/2] maps to
phi = (s + travel/2) * gear_ratio, so 120 deg of servo give 270 deg of valve.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from envs.config import DamperConfig, ServoConfig


class Damper:
    """Damping coefficient as a function of the valve angle, and the gear from the servo."""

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
        return self.fit_A_Ns_per_m * np.exp(self.fit_k_per_deg * phi) + self.fit_c_Ns_per_m

    def damper_deg_for(self, damping_Ns_per_m: ArrayLike) -> NDArray[np.float64]:
        """Inverse of the fit: the valve angle giving a damping coefficient (clipped to range)."""
        b = np.asarray(damping_Ns_per_m, dtype=float)
        excess = np.maximum(b - self.fit_c_Ns_per_m, 1e-12)
        phi = np.log(excess / self.fit_A_Ns_per_m) / self.fit_k_per_deg
        return np.clip(phi, 0.0, self.adjustment_max_deg)

    def damper_deg_from_servo(self, servo_deg: ArrayLike) -> NDArray[np.float64]:
        """Valve angle produced by a servo angle through the gear."""
        s = np.asarray(servo_deg, dtype=float)
        return (s - self.servo_min_deg) * self.gear_ratio

    def servo_deg_for_damper(self, damper_deg: ArrayLike) -> NDArray[np.float64]:
        """Servo angle that sets a valve angle (clipped to the servo's travel)."""
        phi = np.asarray(damper_deg, dtype=float)
        s = phi / self.gear_ratio + self.servo_min_deg
        return np.clip(s, self.servo_min_deg, self.servo_max_deg)
