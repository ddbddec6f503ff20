"""The observation vector: what a policy sees, built by one compiled function for the
environments, the policy controller and the hardware deployer alike.

Entries (float32; each term switchable in `ObservationConfig`, in this order):
    force_rear_kN, force_fore_kN   sensed plantar forces
    theta_rad                      ankle angle, dorsiflexion positive
    theta_dot_rad_s                ankle angular velocity
    last_command                   last action applied, in [-1, 1]
    time_since_heel_strike_s       since the sensed total force last rose past the threshold
Values are clipped into OBSERVATION_BOUNDS.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from envs.config import ObservationConfig

OBSERVATION_TERMS = (
    ("forces", ("force_rear_kN", "force_fore_kN")),
    ("ankle_angle", ("theta_rad",)),
    ("ankle_velocity", ("theta_dot_rad_s",)),
    ("last_command", ("last_command",)),
    ("time_since_heel_strike", ("time_since_heel_strike_s",)),
)
OBSERVATION_BOUNDS = {
    "force_rear_kN": (-1.0, 5.0),
    "force_fore_kN": (-1.0, 5.0),
    "theta_rad": (-math.pi / 2, math.pi / 2),
    "theta_dot_rad_s": (-100.0, 100.0),
    "last_command": (-1.0, 1.0),
    "time_since_heel_strike_s": (0.0, 10.0),
}
# Columns of the per-ankle observation state (`ObservationState.values`).
O_LAST_ACTION, O_TIME_SINCE_STRIKE, O_LOADED = range(3)


def observation_names(cfg: ObservationConfig) -> list[str]:
    """Names of the observation vector's entries, in order, for this configuration."""
    names = [n for key, names in OBSERVATION_TERMS if getattr(cfg, key) for n in names]
    if not names:
        raise ValueError("env.observation: every term is switched off; enable at least one")
    return names


def observation_flags(cfg: ObservationConfig) -> np.ndarray:
    return np.array([getattr(cfg, key) for key, _ in OBSERVATION_TERMS], dtype=np.bool_)


def observation_bounds(names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    low, high = np.array([OBSERVATION_BOUNDS[n] for n in names], dtype=np.float32).T
    return low.copy(), high.copy()


@njit(cache=True)
def observe_into(
    out: np.ndarray, obs_state: np.ndarray, rear_N: float, fore_N: float, theta_rad: float,
    omega_rad_s: float, flags: np.ndarray, low: np.ndarray, high: np.ndarray, threshold_N: float,
) -> None:
    """Update the heel-strike detector of one ankle and write its observation row."""
    loaded = rear_N + fore_N >= threshold_N
    if loaded and obs_state[O_LOADED] == 0.0:
        obs_state[O_TIME_SINCE_STRIKE] = 0.0
    obs_state[O_LOADED] = 1.0 if loaded else 0.0
    k = 0
    if flags[0]:
        out[0] = rear_N * 1e-3
        out[1] = fore_N * 1e-3
        k = 2
    if flags[1]:
        out[k] = theta_rad
        k += 1
    if flags[2]:
        out[k] = omega_rad_s
        k += 1
    if flags[3]:
        out[k] = obs_state[O_LAST_ACTION]
        k += 1
    if flags[4]:
        out[k] = obs_state[O_TIME_SINCE_STRIKE]
        k += 1
    for j in range(k):
        out[j] = min(max(out[j], low[j]), high[j])


class ObservationBuilder:
    """Observations of n ankles from measured quantities, step by step, exactly as the
    environment builds them (for policy controllers in simulation and on the prototype)."""

    def __init__(self, cfg: ObservationConfig, control_dt_s: float) -> None:
        self.cfg = cfg
        self.names = observation_names(cfg)
        self.flags = observation_flags(cfg)
        self.low, self.high = observation_bounds(self.names)
        self.control_dt_s = control_dt_s
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        self.state = np.zeros((n_envs, 3))
        self.state[:, O_LAST_ACTION] = -1.0  # the environment starts at minimum damping
        self.state[:, O_TIME_SINCE_STRIKE] = -self.control_dt_s  # 0 at the first build
        self.out = np.zeros((n_envs, len(self.names)), dtype=np.float32)

    def build(
        self, rear_N: np.ndarray, fore_N: np.ndarray, theta_rad: np.ndarray,
        omega_rad_s: np.ndarray, last_action: np.ndarray,
    ) -> np.ndarray:
        """One control step's observations (n, d); `last_action` in [-1, 1]."""
        self.state[:, O_TIME_SINCE_STRIKE] += self.control_dt_s
        self.state[:, O_LAST_ACTION] = last_action
        for i in range(self.state.shape[0]):
            observe_into(
                self.out[i], self.state[i], float(rear_N[i]), float(fore_N[i]), float(theta_rad[i]),
                float(omega_rad_s[i]), self.flags, self.low, self.high,
                self.cfg.heel_strike_threshold_N,
            )
        return self.out.copy()
