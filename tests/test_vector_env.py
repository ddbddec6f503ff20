"""The batched environment: same trajectories as the single one, SB3's VecEnv contract,
domain randomisation drawn per episode from the configured ranges."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from agents.sb3_vec_env import SB3VecEnv, training_env_seeds
from envs.ankle_env import SemiActiveAnkleEnv
from envs.env_config import EnvConfig, MixtureComponent, RandomisationConfig
from envs.env_core import PARALLEL_MIN_ENVS, _env_step_parallel, _env_step_serial
from envs.kernel_args import BoundKernel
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
    for name, (lo, hi) in RANDOMISED.randomisation.model_dump(exclude={"conditions"}).items():
        values = getattr(s, name)
        assert lo <= values.min() and values.max() <= hi, name
        assert values.std() > 0, name


def test_a_mixture_component_gets_its_share_of_episodes_and_no_mixture_draws_as_before():
    """`env.randomisation_mixture`: each episode draws from a component with its probability
    (here the paper's subject, 75 kg, p = 0.3); an empty mixture leaves every seed's subject
    as it was, so scenario sets and old runs meet the same subjects."""
    paper = RandomisationConfig(body_mass_kg=(75.0, 75.0), damping_scale=(1.0, 1.0))
    mixed = RANDOMISED.model_copy(update={
        "randomisation_mixture": [MixtureComponent(probability=0.3, randomisation=paper)],
    })
    n = 2000
    masses = {}
    for name, cfg in (("plain", RANDOMISED), ("mixed", mixed)):
        venv = AnkleVectorEnv(n, env=cfg)
        venv.reset(seed=3)
        masses[name] = venv.core.batch.subjects.body_mass_kg.copy()
    share = np.mean(masses["mixed"] == 75.0)
    assert abs(share - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n), share
    assert np.mean(masses["plain"] == 75.0) == 0.0
    # the subjects these seeds drew before the mixture existed
    np.testing.assert_allclose(masses["plain"][:3], [55.13895003, 106.58336633, 98.30017542])


def test_a_mixture_must_leave_the_main_ranges_a_share():
    component = {"probability": 0.6, "randomisation": {}}
    with pytest.raises(ValidationError, match="probabilities sum to 1.2"):
        EnvConfig(randomisation_mixture=[component, component])


def test_parallel_kernel_walks_what_the_serial_kernel_walks():
    """At PARALLEL_MIN_ENVS and above the step runs in numba's parallel loop: same results."""
    n, steps = PARALLEL_MIN_ENVS, 300
    actions = np.random.default_rng(2).uniform(-1.3, 1.3, (steps, n)).astype(np.float32)
    runs = []
    for kernel in (_env_step_parallel, _env_step_serial):
        venv = AnkleVectorEnv(n, env=RANDOMISED)
        venv.core.kernel = BoundKernel(kernel)
        obs, _ = venv.reset(seed=5)
        out = [obs]
        for a in actions:
            obs, reward, _, _, _ = venv.step(a)
            out += [obs, reward[:, None].astype(np.float32), venv.core.batch.state.astype(np.float32)]
        runs.append(np.concatenate(out, axis=1))
    assert np.abs(runs[0]).max() > 0
    np.testing.assert_array_equal(runs[0], runs[1])


def test_sb3_adapter_passes_the_batched_env_through_with_episode_ends():
    """SB3VecEnv gives exactly the batched env's observations, rewards and episode ends, the
    last observation of an episode as SB3's terminal_observation."""
    n, cfg = 3, EnvConfig(strides_per_episode=1)
    raw = AnkleVectorEnv(n, env=cfg)
    adapter = SB3VecEnv(AnkleVectorEnv(n, env=cfg))
    raw_obs, _ = raw.reset(seed=training_env_seeds(7, n))
    adapter.seed(7)
    np.testing.assert_array_equal(adapter.reset(), raw_obs)
    actions = np.random.default_rng(0).uniform(-1, 1, (250, n, 1)).astype(np.float32)
    ends = 0
    for a in actions:
        obs, rewards, dones, infos = adapter.step(a)
        raw_obs, raw_rewards, _, truncated, raw_info = raw.step(a)
        np.testing.assert_array_equal(obs, raw_obs)
        np.testing.assert_array_equal(rewards, raw_rewards.astype(rewards.dtype))
        np.testing.assert_array_equal(dones, truncated)
        for i in np.flatnonzero(dones):
            ends += 1
            assert infos[i]["TimeLimit.truncated"]
            np.testing.assert_array_equal(infos[i]["terminal_observation"], raw_info["final_obs"][i])
    assert ends >= n  # every environment finished its one-stride episode at least once


def test_training_seeds_walk_episodes_of_their_own():
    """Run seeds 0 and 1 share no environment's stream (SB3's seed + index would share all
    but one), the same run seed gives the same seeds, and no scenario seed is among them."""
    runs = [training_env_seeds(s, 64) for s in range(5)]
    assert len({seed for run in runs for seed in run}) == 5 * 64
    assert training_env_seeds(3, 64) == runs[3] and min(min(r) for r in runs) >= 1 << 62
    masses = []
    heavy_and_light = EnvConfig(randomisation=RandomisationConfig(body_mass_kg=(50, 110)))
    for run_seed in (0, 1):
        adapter = SB3VecEnv(AnkleVectorEnv(4, env=heavy_and_light))
        adapter.seed(run_seed)
        adapter.reset()
        masses.append(adapter.venv.core.batch.subjects.body_mass_kg.copy())
    assert not np.intersect1d(masses[0], masses[1]).size  # not the same subjects, shifted by one


def test_ppo_with_vecnormalize_trains_on_the_adapter():
    venv = VecNormalize(SB3VecEnv(AnkleVectorEnv(16)))
    venv.seed(3)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(2 * 16 * 32)
    low, high = venv.observation_space.low, venv.observation_space.high
    mean = venv.obs_rms.mean  # statistics of what our env fed through the adapter
    assert np.all((low <= mean) & (mean <= high)) and venv.obs_rms.var[:2].min() > 0
