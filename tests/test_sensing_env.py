"""The magnetometer environment's sensing: one sensor session per episode, read stride after
stride through the same pipeline as the deployer (tare at the start, re-zeroing in swing)."""

from __future__ import annotations

import numpy as np

from envs.force_sensing import MagnetometerForceSensing
from sensing.force_model import NumpyMLP
from sensing.magnetometer import FootSensor
from sensing.pipeline import SensingPipeline
from sensing.sensing_config import FootSensingConfig, StanceConfig, TareConfig


def _pipeline(foot: FootSensingConfig) -> SensingPipeline:
    """Linear 'force models' on the centre z channel, from the simulator's own rest field."""
    rest = FootSensor(foot).true_field_uT(np.zeros((1, 2)))[0]
    sens = FootSensor(foot).true_field_uT(np.array([[100.0, 100.0]]))[0] - rest  # uT per 100 N

    def model(k: int) -> NumpyMLP:
        w = np.zeros((15, 1))
        w[2, 0] = 100.0 / sens[15 * k + 2]
        r = rest[15 * k : 15 * (k + 1)]
        meta = {"recipe": {"tare": False}, "rest_field_uT": r.tolist()}
        return NumpyMLP([w], [np.zeros(1)], r, np.ones(15), meta)

    return SensingPipeline(model(0), model(1), StanceConfig(), TareConfig(), 100.0)


def test_an_episode_is_one_session_and_finished_episodes_are_dropped():
    foot = FootSensingConfig()
    foot.magnetometer.drift_uT_per_s = 2.0  # fast drift: re-zeroing must keep up stride by stride
    sensing = MagnetometerForceSensing(foot, _pipeline(foot), 100.0)
    stride = np.zeros((110, 2))
    stride[:66, 0] = np.sin(np.linspace(0, np.pi, 66)) * 500.0  # stance, then 44 steps of swing
    rng = np.random.default_rng(0)
    errors = []
    for k in range(30):
        sensed = sensing.sense(stride, 1.1 * k, 0.01, rng, 0.0, 0.0, 0.0)
        errors.append(np.sqrt(np.mean((sensed - stride) ** 2)))
    assert len(sensing._sessions) == 1
    session, pipeline = next(iter(sensing._sessions.values()))[1:]
    assert session.samples == 200 + 30 * 110  # the 2 s tare's rest, then every stride in order
    assert pipeline.reference.rezero_frames > 0
    assert np.mean(errors[-5:]) < 1.5 * np.mean(errors[:5])  # drift of 66 uT cancelled in swing
    del rng
    sensing.sense(stride, 0.0, 0.01, np.random.default_rng(1), 0.0, 0.0, 0.0)  # a new episode
    assert len(sensing._sessions) == 1  # the finished episode's session is gone
