"""Gymnasium environment: the damper servo angle of the simulated semi-active ankle.

Action: Box([-1], [1]) mapped linearly onto the servo's travel (default -60..+60 deg, i.e.
valve 0..270 deg). Out-of-range actions are clipped and counted in `info["clipped_actions"]`;
NaN or infinite actions raise ValueError.

Observation: see `envs/observation.py` (sensed rearfoot and forefoot force, ankle angle and
velocity, last command, time since the sensed heel strike; each term switchable).
Reward: see `envs/env_core.py`. Episode: `strides_per_episode` strides, then truncated; each
episode draws a subject from `EnvConfig.randomisation` (or, with its probability, from a
component of `EnvConfig.randomisation_mixture`).

`SemiActiveAnkle-v0` senses forces with Gaussian error; `SemiActiveAnkleMagnetometer-v0` runs
them through the magnetometer simulator and the force MLP, as on the prototype;
`SemiActiveAnkleRandomised-v0` is the training distribution (configs/paper.yaml under the
`randomised` scenario set). Any of them takes `config=`, `overrides=` and `scenario=` (see
`envs/env_options.py`) and `render_mode="rgb_array"` (see `envs/render.py`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from configs.schema import ConfigError
from envs.env_config import DynamicsConfig, EnvConfig, FeedforwardConfig, PhaseEstimateConfig
from envs.env_core import configured_core
from envs.env_options import env_configs
from envs.simulator import S_DAMPER_DEG, S_THETA


class SemiActiveAnkleEnv(gym.Env):
    """See the module docstring for spaces, reward and episode."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self, dynamics: DynamicsConfig | None = None, env: EnvConfig | None = None,
        force_sensing: str | None = None, render_mode: str | None = None,
        config: str | dict | None = None, overrides: list[str] | None = None, scenario: str | None = None,
        feedforward: FeedforwardConfig | None = None, phase: PhaseEstimateConfig | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode={render_mode!r}: supported: None, 'rgb_array'")
        setup = env_configs(config, overrides, scenario, dynamics, env, feedforward, phase)
        self.core = configured_core(
            setup.dynamics, setup.env, force_sensing, 1, setup.feedforward, setup.phase
        )
        self.render_mode = render_mode
        rate_hz = self.core.dynamics_cfg.integrator.control_rate_hz
        self.metadata = {**self.metadata, "render_fps": round(rate_hz)}  # one frame per control step
        self._view = None
        self.dynamics_cfg, self.cfg = self.core.dynamics_cfg, self.core.cfg
        self.names = self.core.names
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(self.core.low, self.core.high, dtype=np.float32)
        self._action = np.zeros(1)
        self._ids = np.zeros(1, dtype=np.int64)
        self._obs = self.core.obs[0]  # the core's observation row (never replaced)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple:
        super().reset(seed=seed)
        self.core.np_randoms[0] = self.np_random
        self.core.reset(self._ids)
        if self.render_mode is not None:
            self._record()
        return self._obs.copy(), {"clipped_actions": 0, "saturated_commands": 0}

    def step(self, action: np.ndarray) -> tuple:
        # the first entry (C order) of whatever shape; `.flat` spares an ndarray the reshape
        self._action[0] = action.flat[0] if isinstance(action, np.ndarray) else np.reshape(action, -1)[0]
        core = self.core
        over = core.step(self._action)
        b = core.batch
        info = {
            "clipped_actions": core.clipped.item(0), "saturated_commands": core.saturated.item(0),
            "gait_pct": b.gait_pct[0, b.step_index.item(0)],
        }
        if self.render_mode is not None:
            self._record()
        return self._obs.copy(), core.rewards.item(0), False, over is not None, info

    def _record(self) -> None:
        from envs.render import StrideView

        if self._view is None:
            self._view = StrideView(self.core.dynamics_cfg.damper.adjustment_max_deg)
        b = self.core.batch
        k = b.step_index[0]
        self._view.add(
            float(b.gait_pct[0, k]), float(np.degrees(b.state[0, S_THETA])), float(b.theta_ref_deg[0, k]),
            float(b.state[0, S_DAMPER_DEG]),
        )

    def render(self) -> np.ndarray | None:
        """An RGB frame of the current stride (render_mode "rgb_array"), else None."""
        if self.render_mode is None or self._view is None:
            return None
        b = self.core.batch
        return self._view.frame(f"stride {int(b.stride_count[0]) + 1}, t = {float(b.time_s[0]):.2f} s")

    def close(self) -> None:
        if self._view is not None:
            self._view.close()
            self._view = None
