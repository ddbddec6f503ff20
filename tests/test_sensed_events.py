"""Gait events from sensed forces against the simulator's truth, and `ankle sensing events`."""

from __future__ import annotations

import numpy as np
import pytest

from agents.event_runs import AFTER_STANDING, AROUND, groups_of, record_events, summarise
from envs.env_config import PhaseEstimateConfig
from envs.sensed_events import (
    FF,
    HO,
    HS,
    TO,
    EventDetector,
    match_strides,
    phase_error_pct,
    timing_summary,
    true_events,
)
from sensing.sensing_config import StanceConfig

DT = 0.01


def _stride_forces(duration_s: float = 1.0, stance_s: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Rearfoot and forefoot force of one stride at DT: the rearfoot loads from the strike and
    unloads at 0.4 s, the forefoot loads from 0.1 s to the end of stance (piecewise linear)."""
    t = np.arange(0.0, duration_s, DT)
    rear = np.interp(t, [0.0, 0.05, 0.3, 0.4, 1.0], [200.0, 600.0, 400.0, 0.0, 0.0])
    fore = np.interp(t, [0.0, 0.1, 0.45, stance_s, 1.0], [0.0, 0.0, 700.0, 0.0, 0.0])
    return rear, fore


def test_the_truth_is_the_stride_start_stance_end_and_the_module_onsets():
    rear, fore = _stride_forces()
    t = np.concatenate([np.arange(100) * DT, 1.0 + np.arange(100) * DT])
    stride = np.repeat([0, 1], 100)
    pct = np.tile(np.arange(100) * 1.0, 2)
    truth = true_events(t, stride, pct, np.array([60.0, 60.0]), np.tile(rear, 2), np.tile(fore, 2))
    # foot-flat: fore = 1 N on the ramp 0.1 -> 0.45 s (700 N over 0.35 s); heel-off: rear = 1 N
    # on 400 -> 0 N over 0.3 -> 0.4 s
    expected = [0.0, 0.1 + 0.35 / 700.0, 0.4 - 0.1 / 400.0, 0.6]
    np.testing.assert_allclose(truth[0], expected, atol=1e-9)
    np.testing.assert_allclose(truth[1], np.add(expected, 1.0), atol=1e-9)


def test_the_detector_finds_each_event_at_its_threshold_and_closes_the_stride():
    stance, phase = StanceConfig(), PhaseEstimateConfig()
    rear, fore = _stride_forces()
    det = EventDetector(stance, phase)
    det.reset(1)
    swing = np.zeros(3)
    for k in range(250):  # three strides after 3 swing steps
        j = k - 3
        r, f = (rear[j % 100], fore[j % 100]) if j >= 0 else (swing[0], swing[0])
        det.update(np.array([k * DT]), np.array([r]), np.array([f]), np.array([-2.0 + 0.01 * (j % 100)]))
    events = det.detected_events(0)
    assert events.shape == (3, 4)
    t0 = 0.03  # the strike: 0 N at 0.02 s, 200 N at 0.03 s; 50 N crossed a quarter of the way
    assert events[0, HS] == pytest.approx(0.02 + 0.25 * DT)
    # foot-flat: the first step whose forefoot share reaches 0.15; heel-off: share >= 0.85;
    # toe-off: the first step under contact_N, each from the forces above
    t = np.arange(100) * DT
    share = fore / np.maximum(rear + fore, 1e-9)
    loaded = rear + fore >= stance.contact_N
    ff = t[np.argmax(share >= stance.heel_strike_max_fore_share)]
    ho = t[np.argmax(share >= stance.dorsiflexion_max_fore_share)]
    to = t[np.argmax(~loaded & (t > 0.1))]
    np.testing.assert_allclose(events[0, [FF, HO, TO]], t0 + np.array([ff, ho, to]), atol=1e-9)
    closed = det.strides[0][0]
    assert closed.period_s == pytest.approx(1.0)
    assert closed.theta_foot_flat_deg == pytest.approx(-2.0 + ff)  # the angle at the foot-flat step
    assert closed.peak_fore_N == pytest.approx(fore.max())
    assert closed.fore_share_at_strike == 0.0


def test_matching_counts_a_bounce_as_a_false_strike_and_a_gap_as_missed():
    truth = np.array([[0.0, 0.1, 0.4, 0.6], [1.0, 1.1, 1.4, 1.6], [2.0, 2.1, 2.4, 2.6]])
    detected = np.array([[0.01, 0.12, 0.35, 0.6], [0.5, np.nan, np.nan, np.nan], [2.02, 2.1, 2.4, 2.7]])
    match = match_strides(truth, detected, np.ones(3))
    np.testing.assert_array_equal(match, [0, -1, 2])


def test_phase_errors_wrap_around_the_cycle_and_summaries_count_the_missed():
    np.testing.assert_allclose(phase_error_pct(np.array([1.0, 99.0, 50.0]), np.array([99.0, 1.0, 40.0])),
                               [2.0, -2.0, 10.0])
    s = timing_summary(np.array([0.010, -0.020, 0.030, np.nan]))
    assert s["median_abs_ms"] == pytest.approx(20.0) and s["bias_ms"] == pytest.approx(10.0)
    assert s["n"] == 3 and s["missed"] == 1


def test_the_strides_either_side_of_a_change_form_their_own_group():
    labels = ["level"] * 5 + ["ramp_ascent"] * 4 + ["stand"] + ["level"] * 3
    groups = groups_of(labels)
    assert [k for k, g in enumerate(groups) if AROUND in g] == [3, 4, 5, 6, 7, 8, 9, 10, 11]
    assert groups[0] == ["level"] and groups[5] == ["ramp_ascent", AROUND]
    assert [k for k, g in enumerate(groups) if AFTER_STANDING in g] == [10]


def test_noise_free_sensing_in_the_simulator_times_heel_strikes_within_a_step():
    """The benchmark end to end on the simulator with exact sensing (Gaussian, no noise): every
    heel strike is found, within one control step of the stride's start, none is false, the
    labels agree everywhere; with strides all alike the phase estimate is the gait clock's."""
    from agents.project_config import ProjectConfig
    from envs.simulator import AnkleBatch, SubjectParameters

    cfg = ProjectConfig()
    batch = AnkleBatch(cfg, 2)
    subjects = SubjectParameters.nominal(cfg, 2)
    subjects.force_noise_N[:] = 0.0
    subjects.stride_variability[:] = 0.0
    batch.reset(seeds=[1, 2], subjects=subjects)
    records = record_events(batch, 8, cfg.sensing.stance, cfg.controllers.phase_estimate, 30.0)
    out = summarise(records, [["level"] * 8] * 2, cfg.sensing.stance)["level"]
    assert out["heel_strike"]["missed"] == 0 and out["heel_strike"]["n"] == 16
    assert out["heel_strike"]["p95_abs_ms"] <= 1e3 * batch.control_dt_s
    assert out["false_strikes"] == 0
    assert out["stance_agreement_pct"] == 100.0
    assert out["phase_p95_abs_pct"] < 1.0


@pytest.fixture(scope="module")
def linear_models(tmp_path_factory):
    """Linear 'force models' on each module's centre z channel, from the simulator's own rest
    field: the benchmark end to end without training a network."""
    from sensing.force_model import FORMAT_VERSION, save_model
    from sensing.magnetometer import CHANNEL_NAMES
    from sensing.sensing_config import FootSensingConfig
    from tests.test_sensing_env import _pipeline

    out = tmp_path_factory.mktemp("linear_models")
    for name, model in zip(("rear", "fore"), _pipeline(FootSensingConfig()).models):
        model.metadata |= {"format_version": FORMAT_VERSION, "channels": CHANNEL_NAMES}
        save_model(model, out / name)
    return out


def test_the_command_writes_every_perturbation_and_group(linear_models, tmp_path, capsys):
    from ankle.cli import main
    from tests.conftest import PAPER_YAML

    out = tmp_path / "events"
    args = ["sensing", "events", "--config", str(PAPER_YAML), "--set",
            f"env.observation.force_model_dir={linear_models}", "--seeds", "1", "--strides", "12",
            "--only", "none", "shear", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "none: heel strike on level: median |error|" in text
    rows = [r.split(",") for r in (out / "events.csv").read_text().splitlines()[1:]]
    groups = {r[1] for r in rows}
    assert {"level", AROUND} <= groups and {r[0] for r in rows} == {"none", "shear"}
    assert len(rows) == 2 * len(groups) * 4  # every perturbation, group and event
    assert (out / "events.png").stat().st_size > 10_000
    assert "### Perturbation: shear" in (out / "summary.md").read_text()


def test_the_command_refuses_an_unknown_perturbation_and_a_bad_patch(linear_models, tmp_path, capsys):
    from ankle.cli import main

    assert main(["sensing", "events", "--only", "quake"]) == 2
    assert "--only 'quake': no such perturbation; allowed: none, force-noise" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("wobble: {perturbation: {force_noise_N: -3}}\n")
    assert main(["sensing", "events", "--perturbations", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "perturbation wobble: sensing.foot.perturbation.force_noise_N" in err and "\n" not in err
