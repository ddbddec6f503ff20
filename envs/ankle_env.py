"""Gymnasium environment: the damper servo angle of the simulated semi-active ankle.

Action: Box([-1], [1]) mapped linearly onto the servo's travel (default -60..+60 deg, i.e.
valve 0..270 deg). Out-of-range actions are clipped and counted in `info["clipped_actions"]`;
NaN or infinite actions raise ValueError.

Observation (float32; each term switchable in `EnvConfig.observation`, in this order):
    force_rear_kN, force_fore_kN   sensed plantar forces (true force + Gaussian error)
    theta_rad                      ankle angle, dorsiflexion positive
    theta_dot_rad_s                ankle angular velocity
    last_command                   last action actually applied, in [-1, 1]
    time_since_heel_strike_s       since the sensed total force last rose past the threshold

Reward per control step (weights in `EnvConfig.reward`): minus the squared tracking error
(deg^2) weighted over stance (10-55 % weighs most), minus servo effort |delta command| (deg),
minus a penalty per new end-stop contact. Episode: `strides_per_episode` strides, then
truncated. One environment is an `AnkleBatch` of one, the same code a batch of thousands runs.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from envs.config import DynamicsConfig, EnvConfig
from envs.metrics import EARLY_MID_STANCE_PCT
from envs.simulator import S_HITS, S_OMEGA, S_THETA, AnkleBatch

OBSERVATION_TERMS = (
    ("forces", ("force_rear_kN", "force_fore_kN")),
    ("ankle_angle", ("theta_rad",)),
    ("ankle_velocity", ("theta_dot_rad_s",)),
    ("last_command", ("last_command",)),
    ("time_since_heel_strike", ("time_since_heel_strike_s",)),
)
# Bounds of each observation entry (values are clipped into them).
OBSERVATION_BOUNDS = {
    "force_rear_kN": (-1.0, 5.0),
    "force_fore_kN": (-1.0, 5.0),
    "theta_rad": (-math.pi / 2, math.pi / 2),
    "theta_dot_rad_s": (-100.0, 100.0),
    "last_command": (-1.0, 1.0),
    "time_since_heel_strike_s": (0.0, 10.0),
}
NOISE_BLOCK = 4096  # sensor-noise draws taken at once (speed), consumed in order


def observation_names(cfg: EnvConfig) -> list[str]:
    """Names of the observation vector's entries, in order, for this configuration."""
    flags = cfg.observation
    return [n for key, names in OBSERVATION_TERMS if getattr(flags, key) for n in names]


class SemiActiveAnkleEnv(gym.Env):
    """See the module docstring for spaces, reward and episode."""

    metadata = {"render_modes": []}

    def __init__(self, dynamics: DynamicsConfig | None = None, env: EnvConfig | None = None) -> None:
        self.dynamics_cfg = dynamics or DynamicsConfig()
        self.cfg = env or EnvConfig()
        self.batch = AnkleBatch(self.dynamics_cfg, n_envs=1)
        self.servo_min_deg = self.dynamics_cfg.servo.min_deg
        self.servo_half_travel_deg = 0.5 * self.dynamics_cfg.servo.travel_deg
        self.names = observation_names(self.cfg)
        if not self.names:
            raise ValueError("env.observation: every term is switched off; enable at least one")
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        low, high = np.array([OBSERVATION_BOUNDS[n] for n in self.names], dtype=np.float32).T
        self._low, self._high = low, high
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._command = np.zeros(1)
        self.clipped_actions = 0

    def _servo_deg(self, action: float) -> float:
        return self.servo_min_deg + (action + 1.0) * self.servo_half_travel_deg

    def _observe(self) -> np.ndarray:
        b, o = self.batch, self.cfg.observation
        i = b.step_index[0]
        if self._noise_index >= NOISE_BLOCK:
            self._draw_noise()
        noise = self._noise[self._noise_index]
        self._noise_index += 1
        rear = b.force_rear_N[0, i] + noise[0]
        fore = b.force_fore_N[0, i] + noise[1]
        total = rear + fore
        if total >= o.heel_strike_threshold_N and not self._loaded:
            self._time_since_strike = 0.0
        self._loaded = total >= o.heel_strike_threshold_N
        values = []
        if o.forces:
            values += [rear * 1e-3, fore * 1e-3]
        if o.ankle_angle:
            values.append(b.state[0, S_THETA])
        if o.ankle_velocity:
            values.append(b.state[0, S_OMEGA])
        if o.last_command:
            values.append(self._last_action)
        if o.time_since_heel_strike:
            values.append(self._time_since_strike)
        return np.clip(np.array(values, dtype=np.float32), self._low, self._high)

    def _draw_noise(self) -> None:
        self._noise = self.np_random.normal(0.0, self.cfg.observation.force_noise_N, (NOISE_BLOCK, 2))
        self._noise_index = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple:
        super().reset(seed=seed)
        self.batch.reset(seeds=[int(self.np_random.integers(2**31))])
        self._last_action = -1.0
        self._time_since_strike = 0.0
        self._loaded = False
        self.clipped_actions = 0
        self._draw_noise()
        return self._observe(), {"clipped_actions": 0}

    def step(self, action: np.ndarray) -> tuple:
        a = float(action[0]) if isinstance(action, np.ndarray) else float(np.reshape(action, -1)[0])
        if not math.isfinite(a):
            raise ValueError(f"action={a}: must be a finite number in [-1, 1]")
        if a < -1.0 or a > 1.0:
            self.clipped_actions += 1
            a = min(max(a, -1.0), 1.0)
        b, r = self.batch, self.cfg.reward
        pct = b.gait_pct[0, b.step_index[0]]
        stance = pct <= b.current_stance_pct[0]
        hits_before = b.state[0, S_HITS]
        self._command[0] = self._servo_deg(a)
        b.step(self._command)
        error_deg = math.degrees(b.state[0, S_THETA]) - b.theta_ref_deg[0, b.step_index[0]]
        if EARLY_MID_STANCE_PCT[0] <= pct <= EARLY_MID_STANCE_PCT[1]:
            weight = r.early_mid_stance_weight
        else:
            weight = r.other_stance_weight if stance else 0.0
        effort_deg = abs(a - self._last_action) * self.servo_half_travel_deg
        reward = (
            -r.tracking_weight_per_deg2 * weight * error_deg * error_deg
            - r.effort_weight_per_deg * effort_deg
            - r.end_stop_penalty * (b.state[0, S_HITS] - hits_before)
        )
        self._last_action = a
        self._time_since_strike += b.control_dt_s
        truncated = bool(b.stride_count[0] >= self.cfg.strides_per_episode)
        info = {"clipped_actions": self.clipped_actions, "gait_pct": pct}
        return self._observe(), float(reward), False, truncated, info
