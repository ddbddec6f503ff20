"""The batched environment: same trajectories as the single one, SB3's VecEnv contract,
domain randomisation drawn per episode from the configured ranges."""

from __future__ import annotations

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from agents.vec_env import SB3VecEnv
from envs.ankle_env import SemiActiveAnkleEnv
from envs.config import EnvConfig
from envs.vector_env import AnkleVectorEnv

RANDOMISED = EnvConfig(
    strides_per_episode=2,
    randomisation={
        "body_mass_kg": (50.0, 110.0), "walking_speed_m_s": (0.9, 1.6),
        "stride_variability": (0.0, 1.0), "force_noise_N": (2.0, 10.0),
        "force_offset_N": (-10.0, 10.0), "force_drift_N_per_s": (-2.0, 2.0),
        "servo_slew_deg_per_s": (250.0, 500.0), "servo_latency_s": (0.0, 0.04),
        "damping_scale": (0.85, 1.15),
    },
)


def single_runs(cfg: EnvConfig, seeds: list[int], actions: np.ndarray) -> list[np.ndarray]:
    runs = []
    for k, seed in enumerate(seeds):
        env = SemiActiveAnkleEnv(env=cfg)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for t in range(actions.shape[0]):
            obs, reward, _, truncated, _ = env.step(actions[t, k : k + 1])
            out.append(np.append(obs, np.float32(reward)))
            if truncated:
                obs, _ = env.reset()
                out.append(obs)
        runs.append(np.concatenate(out))
    return runs


def test_batch_walks_exactly_what_single_environments_walk_with_randomisation():
    n, steps = 5, 500  # two-stride episodes: several autoresets on the way
    actions = np.random.default_rng(1).uniform(-1.3, 1.3, (steps, n)).astype(np.float32)
    venv = AnkleVectorEnv(n, env=RANDOMISED)
    obs, _ = venv.reset(seed=20)
    runs = [[o] for o in obs]
    resets = 0
    for t in range(steps):
        obs, reward, _, truncated, info = venv.step(actions[t])
        for k in range(n):
            last = info["final_obs"][k] if truncated[k] else obs[k]
            runs[k].append(np.append(last, np.float32(reward[k])))
            if truncated[k]:
                runs[k].append(obs[k])
                resets += 1
    assert resets >= n
    for batched, single in zip(runs, single_runs(RANDOMISED, list(range(20, 20 + n)), actions)):
        np.testing.assert_array_equal(np.concatenate(batched), single)


def test_randomisation_draws_subjects_inside_the_configured_ranges():
    venv = AnkleVectorEnv(64, env=RANDOMISED)
    venv.reset(seed=0)
    s = venv.core.batch.subjects
    for name, (lo, hi) in RANDOMISED.randomisation.model_dump().items():
        values = getattr(s, name)
        assert lo <= values.min() and values.max() <= hi, name
        assert values.std() > 0, name


def test_sb3_trains_on_the_adapter_with_vecnormalize():
    venv = VecNormalize(SB3VecEnv(AnkleVectorEnv(16)))
    venv.seed(3)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(2 * 16 * 32)
    assert model.num_timesteps == 2 * 16 * 32
    obs = venv.reset()
    _, _, dones, infos = venv.step(model.predict(obs)[0])
    assert obs.shape == (16, 6) and dones.shape == (16,)


def test_sb3_sees_episode_ends_with_the_terminal_observation():
    venv = SB3VecEnv(AnkleVectorEnv(3, env=EnvConfig(strides_per_episode=1)))
    venv.seed(0)
    venv.reset()
    for _ in range(200):
        _, _, dones, infos = venv.step(np.zeros((3, 1), dtype=np.float32))
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert infos[i]["TimeLimit.truncated"] and infos[i]["terminal_observation"].shape == (6,)
            return
    raise AssertionError("no episode ended within 200 steps")
