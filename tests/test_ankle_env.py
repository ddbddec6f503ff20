"""The Gymnasium environment: checkers, determinism, bad actions."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs  # noqa: F401 - registers SemiActiveAnkle-v0
from envs.ankle_env import SemiActiveAnkleEnv
from envs.env_config import EnvConfig


def test_passes_gymnasium_and_sb3_checkers_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("SemiActiveAnkle-v0").unwrapped)
        sb3_check_env(SemiActiveAnkleEnv(), warn=True)


def rollout(seed: int, steps: int = 150) -> np.ndarray:
    env = gym.make("SemiActiveAnkle-v0")
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out = [obs]
    for _ in range(steps):
        obs, reward, _, _, _ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        out.append(np.append(obs, reward))
    return np.concatenate(out)


def test_deterministic_under_a_seed():
    assert np.array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_nan_action_raises_and_out_of_range_is_clipped_and_counted():
    env = SemiActiveAnkleEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], dtype=np.float32))
    _, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
    assert info["clipped_actions"] == 1


def test_episode_is_n_strides_and_terms_are_switchable():
    env = SemiActiveAnkleEnv(env=EnvConfig(strides_per_episode=1))
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, _, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        steps += 1
    assert 100 <= steps <= 120  # one 1.1 s stride at 100 Hz
    cfg = EnvConfig()
    cfg.observation.time_since_heel_strike = False
    cfg.observation.last_command = False
    assert SemiActiveAnkleEnv(env=cfg).observation_space.shape == (4,)


@pytest.mark.slow  # trains a force model unless one is cached (~10-40 s)
def test_magnetometer_variant_senses_forces_through_the_simulator_and_mlp():
    from agents.project_config import load_config
    from envs.force_sensing import MagnetometerForceSensing, default_force_models
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML, ["sensing.force_model.epochs=50"])  # quick model, cached
    model_dir = default_force_models(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    env_cfg = EnvConfig(observation={"force_model_dir": str(model_dir)})
    env = gym.make("SemiActiveAnkleMagnetometer-v0", env=env_cfg).unwrapped
    assert isinstance(env.core.batch.force_sensing, MagnetometerForceSensing)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    for seed in range(40):  # every session's offsets tare away: a simulated rest is never refused
        env.reset(seed=seed)
    env.reset(seed=0)
    b = env.core.batch
    n = int(b.steps_in_stride[0]) + 1
    for sensed, true in ((b.sensed_rear_N, b.force_rear_N), (b.sensed_fore_N, b.force_fore_N)):
        rmse = np.sqrt(np.mean((sensed[0, :n] - true[0, :n]) ** 2))
        assert rmse < 0.08 * true[0, :n].max()


def test_the_reward_weighs_each_error_by_the_phase_it_is_measured_at():
    """A step's tracking term is the error of the state after it, so its stance window is
    read at that state's gait phase (k + 1), as the reported RMSE 10-55 % reads it."""
    from envs.env_config import EnvConfig, RewardConfig

    reward = RewardConfig(effort_weight_per_deg=0.0, end_stop_penalty=0.0, other_stance_weight=0.0)
    env = SemiActiveAnkleEnv(env=EnvConfig(reward=reward, strides_per_episode=1))
    env.reset(seed=0)
    batch = env.core.batch
    weighed, unweighed = [], []
    for _ in range(int(batch.steps_in_stride[0])):
        k = int(batch.step_index[0])
        after_pct = float(batch.gait_pct[0, k + 1])
        _, r, _, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        (weighed if 10.0 <= after_pct <= 55.0 else unweighed).append(r)
        if truncated:
            break
    assert np.all(np.array(unweighed) == 0.0) and np.all(np.array(weighed) < 0.0)
