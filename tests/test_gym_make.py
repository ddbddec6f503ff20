"""`gym.make` for researchers: config path or dict, overrides, scenario, the registered training
distribution, clear errors, and rgb_array frames that RecordVideo can write."""

from __future__ import annotations

import importlib.util

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers the ids
from agents.project_config import load_config
from agents.train_config import load_train_config
from agents.training import project_config
from configs.schema import ConfigError
from envs.scenario_sets import load_scenario
from tests.conftest import PAPER_YAML


def same_simulator(a, b) -> bool:
    """The simulator's sections of two configurations (a gym file's, a project's) agree."""
    from envs.env_config import DynamicsConfig

    return all(getattr(a, key) == getattr(b, key) for key in DynamicsConfig.model_fields)


def test_config_path_dict_and_overrides(tmp_path):
    env = gym.make("SemiActiveAnkle-v0", config=str(PAPER_YAML), overrides=["gait.body_mass_kg=90"]).unwrapped
    assert env.dynamics_cfg.gait.body_mass_kg == 90.0
    assert same_simulator(env.dynamics_cfg, load_config(PAPER_YAML, ["gait.body_mass_kg=90"]))
    # the residual action's base schedule comes from the same file's controllers section
    paper = load_config(PAPER_YAML)
    assert env.core.feedforward == paper.controllers.feedforward
    one_point = "controllers.feedforward.points=[{gait_pct: 0.0, damper_deg: 10.0}]"
    moved = gym.make("SemiActiveAnkle-v0", config=str(PAPER_YAML), overrides=[one_point]).unwrapped
    assert [p.damper_deg for p in moved.core.feedforward.points] == [10.0]
    residual = gym.make(
        "SemiActiveAnkle-v0", config="paper", overrides=["env.action.mode=residual"]
    ).unwrapped
    assert residual.core.feedforward == paper.controllers.feedforward
    env = gym.make("SemiActiveAnkle-v0", config={"env": {"strides_per_episode": 1}}).unwrapped
    assert env.cfg.strides_per_episode == 1
    obs, _ = env.reset(seed=0)
    steps = 0
    while True:
        obs, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert 90 < steps < 140  # one stride of about 1.1 s at 100 Hz


def test_registered_randomised_id_is_the_training_distribution():
    env = gym.make("SemiActiveAnkleRandomised-v0").unwrapped
    trained = project_config(load_train_config("configs/train/ppo.yaml"))
    assert env.cfg.randomisation == trained.env.randomisation == load_scenario("randomised").randomisation
    assert same_simulator(env.dynamics_cfg, trained)
    masses = set()
    for seed in range(4):
        env.reset(seed=seed)
        masses.add(float(env.core.batch.subjects.body_mass_kg[0]))
    assert len(masses) == 4 and all(50.0 <= m <= 110.0 for m in masses)
    vec = gym.make_vec(
        "SemiActiveAnkle-v0", num_envs=3, vectorization_mode="vector_entry_point", scenario="randomised"
    )
    assert vec.unwrapped.cfg.randomisation == env.cfg.randomisation


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"config": "nope.yaml"}, ["config nope.yaml", "file not found", "paper"]),
        ({"overrides": ["gait.body_mass_kg=-5"]}, ["gait.body_mass_kg=-5", "greater than 20"]),
        ({"overrides": "gait.body_mass_kg=80"}, ["overrides", "list"]),
        ({"config": {"gait": {"body_mas_kg": 80}}}, ["unknown key 'gait.body_mas_kg'", "body_mass_kg"]),
        ({"scenario": "windy"}, ["unknown scenario set 'windy'", "randomised"]),
        ({"render_mode": "ansi"}, ["render_mode='ansi'", "rgb_array"]),
        ({"config": 3}, ["config", "int"]),
    ],
)
def test_bad_values_raise_one_line(kwargs, words):
    with pytest.raises(ConfigError) as err:
        gym.make("SemiActiveAnkle-v0", **kwargs)
    assert "\n" not in str(err.value)
    for w in words:
        assert w in str(err.value)


def test_rgb_array_frames_follow_the_stride():
    env = gym.make("SemiActiveAnkle-v0", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(40):
        env.step(np.ones(1, dtype=np.float32))
    later = env.render()
    assert first.shape == later.shape == (360, 480, 3) and later.dtype == np.uint8
    assert not np.array_equal(first, later)  # the stride's lines grew
    assert env.metadata["render_fps"] == 100
    env.close()
    plain = gym.make("SemiActiveAnkle-v0")
    plain.reset(seed=0)
    assert plain.render() is None


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("moviepy") is None, reason="RecordVideo needs moviepy (the zoo extra)"
)
def test_record_video_writes_an_episode(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(
        gym.make("SemiActiveAnkle-v0", render_mode="rgb_array", config={"env": {"strides_per_episode": 1}}),
        str(tmp_path / "video"),
        episode_trigger=lambda k: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "video").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 5_000


def test_the_env_derives_its_heel_strike_threshold_from_contact_n_as_the_commands_do():
    from configs.schema import ConfigError

    env = gym.make("SemiActiveAnkle-v0", config={"sensing": {"stance": {"contact_N": 65}}}).unwrapped
    assert env.core.phase_cfg.heel_strike_N == 65.0
    project = load_config(None, ["sensing.stance.contact_N=65"])
    assert env.core.phase_cfg.heel_strike_N == project.controllers.phase_estimate.heel_strike_N
    with pytest.raises(ConfigError, match="heel_strike_N=70: derived from sensing.stance.contact_N"):
        gym.make("SemiActiveAnkle-v0", config={"controllers": {"phase_estimate": {"heel_strike_N": 70}}})
