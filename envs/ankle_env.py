"""Gymnasium environment: the damper servo angle of the simulated semi-active ankle.

Action: Box([-1], [1]) mapped linearly onto the servo's travel (default -60..+60 deg, i.e.
valve 0..270 deg). Out-of-range actions are clipped and counted in `info["clipped_actions"]`;
NaN or infinite actions raise ValueError.

Observation: see `envs/observation.py` (sensed rearfoot and forefoot force, ankle angle and
velocity, last command, time since the sensed heel strike; each term switchable).
Reward: see `envs/env_core.py`. Episode: `strides_per_episode` strides, then truncated; each
episode draws a subject from `EnvConfig.randomisation`.

`SemiActiveAnkle-v0` senses forces with Gaussian error; `SemiActiveAnkleMagnetometer-v0` runs
them through the magnetometer simulator and the force MLP, as on the prototype.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from envs.config import DynamicsConfig, EnvConfig
from envs.env_core import configured_core


class SemiActiveAnkleEnv(gym.Env):
    """See the module docstring for spaces, reward and episode."""

    metadata = {"render_modes": []}

    def __init__(
        self, dynamics: DynamicsConfig | None = None, env: EnvConfig | None = None,
        force_sensing: str | None = None,
    ) -> None:
        self.core = configured_core(dynamics, env, force_sensing, 1)
        self.dynamics_cfg, self.cfg = self.core.dynamics_cfg, self.core.cfg
        self.names = self.core.names
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(self.core.low, self.core.high, dtype=np.float32)
        self._action = np.zeros(1)
        self._ids = np.zeros(1, dtype=np.int64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple:
        super().reset(seed=seed)
        self.core.np_randoms[0] = self.np_random
        self.core.reset(self._ids)
        return self.core.obs[0].copy(), {"clipped_actions": 0}

    def step(self, action: np.ndarray) -> tuple:
        self._action[0] = np.reshape(action, -1)[0]
        over = self.core.step(self._action)
        b = self.core.batch
        info = {"clipped_actions": int(self.core.clipped[0]), "gait_pct": b.gait_pct[0, b.step_index[0]]}
        return self.core.obs[0].copy(), float(self.core.rewards[0]), False, over is not None, info
