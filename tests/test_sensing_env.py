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


def _stance_then_swing() -> np.ndarray:
    stride = np.zeros((110, 2))
    stride[:66, 0] = np.sin(np.linspace(0, np.pi, 66)) * 500.0  # stance, then 44 steps of swing
    return stride


def test_an_episode_is_one_session_read_stride_after_stride():
    foot = FootSensingConfig()
    foot.magnetometer.drift_uT_per_s = 2.0  # fast drift: re-zeroing must keep up stride by stride
    sensing = MagnetometerForceSensing(foot, _pipeline(foot), 100.0)
    stride = _stance_then_swing()
    session = sensing.open_session(np.random.default_rng(0))
    assert session.sensor_session is None  # opening draws nothing; the first stride starts it
    errors = []
    for k in range(30):
        sensed = session.sense(stride, 1.1 * k, 0.01, 0.0, 0.0, 0.0)
        errors.append(np.sqrt(np.mean((sensed - stride) ** 2)))
    assert session.sensor_session.samples == 200 + 30 * 110  # the 2 s tare's rest, then every stride
    assert session.pipeline.reference.rezero_frames > 0
    assert np.mean(errors[-5:]) < 1.5 * np.mean(errors[:5])  # drift of 66 uT cancelled in swing


def test_sessions_are_objects_not_keyed_by_their_generator():
    """Equal generators give equal sessions whoever else holds them (the old table keyed by
    id(rng) and emptied by reference counts did not promise that), and two sessions read side
    by side do not share state."""
    foot = FootSensingConfig()
    sensing = MagnetometerForceSensing(foot, _pipeline(foot), 100.0)
    stride = _stance_then_swing()
    rng_a = np.random.default_rng(3)
    held = [rng_a, rng_a]  # extra references to the generator change nothing
    a = sensing.open_session(held[0])
    b = sensing.open_session(np.random.default_rng(3))
    c = sensing.open_session(np.random.default_rng(4))
    for k in range(3):
        sa = a.sense(stride, 1.1 * k, 0.01, 0.0, 0.0, 0.0)
        sc = c.sense(stride, 1.1 * k, 0.01, 0.0, 0.0, 0.0)  # interleaved with a
        np.testing.assert_array_equal(sa, b.sense(stride, 1.1 * k, 0.01, 0.0, 0.0, 0.0))
        assert not np.array_equal(sa, sc)


def test_the_batch_opens_a_session_per_seeded_episode_and_a_clone_its_own():
    from agents.project_config import ProjectConfig
    from envs.simulator import AnkleBatch

    foot = FootSensingConfig()
    sensing = MagnetometerForceSensing(foot, _pipeline(foot), 100.0)
    batch = AnkleBatch(ProjectConfig(), 2, force_sensing=sensing)
    batch.reset(seeds=[1, 2])
    first = list(batch.sensor_sessions)
    batch.step(np.zeros(2))
    batch.reset(seeds=[None, 2])  # ankle 0 walks on in its session; ankle 1 starts a new one
    assert batch.sensor_sessions[0] is first[0] and batch.sensor_sessions[1] is not first[1]
    assert first[0].sensor_session.samples > first[1].sensor_session.samples
    twin = batch.clone_ankle(1, 2)
    assert all(s is not batch.sensor_sessions[1] for s in twin.sensor_sessions)
    np.testing.assert_array_equal(twin.sensed_rear_N[0], batch.sensed_rear_N[1])  # the present stride
