"""The `mode-aware` baseline: features of a sensed stride, the nearest class, the switch of
schedule, standing, deployability (no gait clock, no true mode) and its calibration."""

from __future__ import annotations

import numpy as np
import pytest

from agents.controllers import ControllerInput
from agents.mode_aware import (
    STANDING,
    ModeAwareController,
    mode_confusion,
    nearest_class,
    stride_feature_vector,
)
from agents.project_config import MODE_FEATURES, ModeAwareConfig, ModeClass, ProjectConfig
from envs.damper import Damper
from envs.env_config import FeedforwardConfig, FeedforwardPoint
from envs.sensed_events import StrideFeatures


def _flat(deg: float) -> FeedforwardConfig:
    return FeedforwardConfig(points=[FeedforwardPoint(gait_pct=0.0, damper_deg=deg)])


def _two_classes() -> ModeAwareConfig:
    """A quick class (1.0 s strides, valve 30 deg) and a slow one (1.6 s, valve 240 deg)."""
    quick = [1.0, 0.6, 0.0, 0.0, 0.1, 0.6]
    slow = [1.6, 0.6, 0.0, 0.0, 0.1, 0.6]
    return ModeAwareConfig(
        classes={
            "quick": ModeClass(mode="level", speed_m_s=1.6, schedule=_flat(30.0), centroid=quick),
            "slow": ModeClass(mode="stairs_ascent", schedule=_flat(240.0), centroid=slow),
        },
        feature_scale=[0.1, 0.05, 0.1, 1.0, 0.05, 0.1],
        start="quick",
    )


def test_a_stride_reads_as_its_features():
    s = StrideFeatures(np.array([1.0, 1.1, 1.4, 1.62]), 1.05, -3.0, -5.5, 300.0, 700.0, 0.25)
    np.testing.assert_allclose(stride_feature_vector(s), [1.05, 0.62 / 1.05, 0.25, -2.5, 0.1 / 1.05, 0.7])
    assert len(stride_feature_vector(s)) == len(MODE_FEATURES)


def test_the_nearest_class_leaves_unseen_features_out():
    centroids = np.array([[1.0, 0.0], [2.0, 10.0]])
    assert nearest_class(np.array([1.2, 9.0]), centroids, np.array([1.0, 1.0])) == 1
    assert nearest_class(np.array([1.2, np.nan]), centroids, np.array([1.0, 1.0])) == 0
    assert nearest_class(np.array([1.9, 0.0]), centroids, np.array([0.1, 100.0])) == 1  # scaled


def _step(ctrl: ModeAwareController, t: float, rear: float, fore: float) -> float:
    one = np.array
    return float(ctrl.act(ControllerInput(one([t]), one([np.nan]), one([rear]), one([fore]),
                                          one([0.0]), one([0.0]), one([0.0])))[0])


def _walk(ctrl: ModeAwareController, t0: float, period_s: float, strides: int) -> tuple[float, float]:
    """Strides of a plain loading pattern (heel, then forefoot, then swing) at DT = 0.01 s; the
    command and time at the last step."""
    t, command = t0, 0.0
    for _ in range(strides):
        for k in range(int(round(period_s / 0.01))):
            share = k * 0.01 / period_s / 0.6  # stance: the first 60 %
            rear, fore = (800.0 * (1 - share), 800.0 * share) if share < 1 else (0.0, 0.0)
            command = _step(ctrl, t, rear, fore)
            t += 0.01
    return t, command


def test_the_controller_switches_schedule_one_stride_late_and_holds_while_standing():
    cfg = ProjectConfig()
    damper = Damper(cfg.damper, cfg.servo)
    ctrl = ModeAwareController(damper, _two_classes(), cfg.sensing.stance, cfg.controllers.phase_estimate)
    servo_30, servo_240, servo_stand = (float(damper.servo_deg_for_damper(v)) for v in (30.0, 240.0, 270.0))
    t, command = _walk(ctrl, 0.0, 1.6, 3)
    assert ctrl.modes == ["slow"] and command == pytest.approx(servo_240)  # read from the 1.6 s strides
    t, command = _walk(ctrl, t, 1.0, 1)
    assert ctrl.modes == ["slow"]  # the first quick stride has not closed yet
    t, command = _walk(ctrl, t, 1.0, 2)
    assert ctrl.modes == ["quick"] and command == pytest.approx(servo_30)
    for _ in range(250):  # standing: loaded, no heel strike for 2.5 s
        command = _step(ctrl, t, 400.0, 300.0)
        t += 0.01
    assert ctrl.modes == [STANDING] and command == pytest.approx(servo_stand)


def test_it_needs_no_gait_clock_and_no_true_mode():
    """On a walk in the simulator, the commands are the same whether the readings carry the
    simulator's gait clock or NaN (as on the prototype), and the batch's labels are never read."""
    from agents.project_config import load_config
    from agents.registry import make_controller
    from agents.rollout import reading_of
    from envs.env_config import WalkSegment
    from envs.simulator import AnkleBatch
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML)
    runs = []
    for blind in (False, True):
        batch = AnkleBatch(cfg, 1)
        plan = batch.walk_library.plan(
            [WalkSegment(mode="level", speed_m_s=1.2, strides=3),
             WalkSegment(mode="stairs_ascent", strides=3)], 7, 1.2,
        )
        batch.reset(seeds=[3], walks=[plan])
        ctrl = make_controller("mode-aware", cfg)
        ctrl.reset(1)
        commands = []
        while batch.stride_count[0] < 7:
            r = reading_of(batch)
            if blind:
                r.gait_pct[:] = np.nan
                batch.stride_label[:] = -99  # a controller reading the truth would break here
            commands.append(float(ctrl.act(r)[0]))
            batch.step(np.array(commands[-1:]))
        runs.append(np.array(commands))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_an_uncalibrated_config_is_refused_in_one_line():
    from agents.registry import make_controller

    cfg = ProjectConfig()
    cfg.controllers.mode_aware = ModeAwareConfig(classes={}, feature_scale=[])
    with pytest.raises(ValueError, match="mode_aware has no classes; calibrate them with `ankle calibrate"):
        make_controller("mode-aware", cfg)
    with pytest.raises(ValueError, match="start='ramp'"):
        ModeAwareConfig.model_validate({**_two_classes().model_dump(), "start": "ramp"})


def test_class_features_find_the_mode_s_own_stride_time():
    """The strides a class's subjects walk read back, through the sensed events, at the stride
    time the walk's data gives (Camargo's stairs ascent: 1.6686 s), within its variability."""
    from agents.project_config import load_config
    from ankle.calibrate import MODE_CLASSES, class_features
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML)
    features = class_features(cfg, MODE_CLASSES["stairs_ascent"], cfg.controllers.feedforward)
    assert features.shape[1] == len(MODE_FEATURES) and features.shape[0] >= 30
    assert np.median(features[:, 0]) == pytest.approx(1.6686, rel=0.05)
    assert np.all(np.isfinite(features[:, :3]))


def test_the_confusion_counts_every_stride_of_a_walk_and_sees_standing():
    from agents.project_config import load_config
    from agents.registry import make_controller
    from agents.scenario_runs import load_scenario, scenario_batch
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML)
    scenario = load_scenario("walk-example")
    controller = make_controller("mode-aware", cfg)
    table = mode_confusion(scenario_batch(cfg, scenario, [0]), controller, scenario.strides)
    assert sum(sum(row.values()) for row in table.values()) == scenario.strides
    assert table["stand"] == {STANDING: 1}
    assert sum(table["level"].values()) == 9
