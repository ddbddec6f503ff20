"""Stable-Baselines3's `VecEnv` over the batched ankle environment (no per-env Python loop).

SB3 expects same-step autoreset, `dones` = terminated or truncated, and the last observation
of a finished episode in `infos[i]["terminal_observation"]` with
`infos[i]["TimeLimit.truncated"]` telling a time limit from a real end: exactly what
`AnkleVectorEnv` already produces, renamed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvStepReturn

from envs.vector_env import AnkleVectorEnv

TRAINING_SEED_BIT = 1 << 62  # set in every training env's seed: no scenario set's seed has it


def training_env_seeds(run_seed: int, n_envs: int) -> list[int]:
    """Each training environment's seed for a run seeded `run_seed`: a stream of its own for
    every (run seed, env) pair. SB3's default, run seed + env index, gives runs 0 and 1 the
    same episodes in all but one env, so "independent" training seeds would share almost
    all their subjects, strides and sensor noise."""
    return [
        int(np.random.SeedSequence([run_seed, i]).generate_state(1, np.uint64)[0] >> 2) | TRAINING_SEED_BIT
        for i in range(n_envs)
    ]


class RunSeeded:
    """VecEnv.seed with `training_env_seeds` in place of SB3's seed + index."""

    num_envs: int

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._seeds = training_env_seeds(seed, self.num_envs)
        return self._seeds


class SeededDummyVecEnv(RunSeeded, DummyVecEnv):
    """SB3's DummyVecEnv (one Python env per slot, for comparison), seeded per run and env."""


class SB3VecEnv(RunSeeded, VecEnv):
    """`AnkleVectorEnv` seen through SB3's VecEnv interface."""

    def __init__(self, venv: AnkleVectorEnv) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions = np.zeros((venv.num_envs, 1), dtype=np.float32)

    def reset(self) -> np.ndarray:
        seed = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if "final_obs" in info:
            clipped = info["final_info"]["clipped_actions"]
            for i in np.flatnonzero(info["_final_obs"]):
                infos[i] = {
                    "terminal_observation": info["final_obs"][i],
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                    "clipped_actions": int(clipped[i]),
                }
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        raise NotImplementedError(
            f"env_method({method_name!r}): the batched environment has no per-environment objects"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def _get_indices(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)
