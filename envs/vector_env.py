"""The batched environment: n ankle environments stepped at once by one compiled kernel.

A Gymnasium `VectorEnv` with same-step autoreset: when an environment's episode ends, the
returned observation is already its next episode's first one, and the last one is in
`infos["final_obs"]` (masked by `infos["_final_obs"]`), as in `SyncVectorEnv(...,
autoreset_mode=SAME_STEP)`. `reset(seed=s)` seeds environment i with s + i, so environment i
walks exactly what `SemiActiveAnkleEnv` seeded with s + i walks. For SB3, wrap it with
`agents.sb3_vec_env.SB3VecEnv`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from envs.env_config import DynamicsConfig, EnvConfig, FeedforwardConfig, PhaseEstimateConfig
from envs.env_core import configured_core
from envs.env_options import env_configs


class AnkleVectorEnv(VectorEnv):
    """`num_envs` copies of `SemiActiveAnkleEnv` in one batch (see module docstring)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self, num_envs: int = 256, dynamics: DynamicsConfig | None = None,
        env: EnvConfig | None = None, force_sensing: str | None = None,
        config: str | dict | None = None, overrides: list[str] | None = None, scenario: str | None = None,
        feedforward: FeedforwardConfig | None = None, phase: PhaseEstimateConfig | None = None,
        **_unused: Any,
    ) -> None:
        setup = env_configs(config, overrides, scenario, dynamics, env, feedforward, phase)
        self.num_envs = num_envs
        self.core = configured_core(
            setup.dynamics, setup.env, force_sensing, num_envs, setup.feedforward, setup.phase
        )
        self.dynamics_cfg, self.cfg = self.core.dynamics_cfg, self.core.cfg
        self.names = self.core.names
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.single_observation_space = gym.spaces.Box(self.core.low, self.core.high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._all = np.arange(num_envs)
        self._actions = np.zeros(num_envs)
        self._no_flags = np.zeros(num_envs, dtype=bool)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every environment; seed None continues each one's generator."""
        if isinstance(seed, list):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed: {len(seed)} seeds given for {self.num_envs} environments")
            seeds = seed
        else:
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        for i, s in enumerate(seeds):
            if s is not None:
                self.core.seed(i, s)
        self.core.reset(self._all)
        return self.core.obs.copy(), {}

    def step(self, actions: np.ndarray) -> tuple:
        """Step every environment; finished episodes restart at once (module docstring)."""
        self._actions[:] = np.reshape(actions, self.num_envs)
        over = self.core.step(self._actions)
        infos: dict[str, Any] = {}
        truncations = self._no_flags.copy()
        if over is not None:
            truncations[over] = True
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in over:
                final_obs[i] = self.core.obs[i].copy()
            infos["final_obs"], infos["_final_obs"] = final_obs, truncations.copy()
            infos["final_info"] = {
                "clipped_actions": self.core.clipped.copy(), "_clipped_actions": truncations.copy(),
                "saturated_commands": self.core.saturated.copy(), "_saturated_commands": truncations.copy(),
            }
            infos["_final_info"] = truncations.copy()
            self.core.reset(over)
        return self.core.obs.copy(), self.core.rewards.copy(), self._no_flags.copy(), truncations, infos
