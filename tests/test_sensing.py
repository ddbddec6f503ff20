"""Sensing stack: magnetometer simulator, datasets, force MLP, stance classifier, pipeline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sensing.datasets import (
    Dataset,
    DatasetError,
    cyclic_force_profile,
    eflesh_recordings,
    instron_force_profile,
    read_csv,
    read_eflesh,
    synthesize,
    write_csv,
)
from sensing.force_model import (
    ModelFormatError,
    NumpyMLP,
    error_figures,
    predict,
    save_model,
    train_force_model,
)
from sensing.magnetometer import CHANNEL_NAMES, FootSensor, Lattice
from sensing.pipeline import SensingPipeline
from sensing.sensing_config import FootSensingConfig, ForceModelRecipe, LatticeConfig, StanceConfig
from sensing.stance import Stance, StanceTracker, classify

# ---- magnetometer simulator -------------------------------------------------------------


def test_smaller_cells_are_stiffer_and_lattice_stiffens():
    d = np.linspace(0.5, 3.0, 6)
    f = {c: Lattice(LatticeConfig(cell_size_mm=c)).force_N(d) for c in (4.0, 4.5, 4.75)}
    assert np.all(f[4.0] > f[4.5]) and np.all(f[4.5] > f[4.75])
    assert np.all(np.diff(np.diff(f[4.75])) > 0)  # nonlinear, stiffening


def test_unloading_lags_loading():
    lat = Lattice(LatticeConfig())
    force = np.concatenate([np.linspace(0, 470, 200), np.linspace(470, 0, 200)])
    d = lat.compression_with_hysteresis_mm(force)
    k_load, k_unload = np.argmin(np.abs(force[:200] - 235)), 200 + np.argmin(np.abs(force[200:] - 235))
    assert d[k_unload] > d[k_load] * 1.02


def test_field_grows_with_load_and_readout_is_quantised_saturated_and_seeded():
    cfg = FootSensingConfig()
    sensor = FootSensor(cfg)
    forces = np.column_stack([np.linspace(0, 700, 50), np.zeros(50)])
    field = sensor.true_field_uT(forces, hysteresis=False)
    assert np.all(np.diff(field[:, 2]) > 0)  # centre z of the loaded module rises with load
    assert 3000 < field[0, 2] < 15000  # rest fields of a few mT, as in eFlesh
    a = sensor.read(forces, 100.0, np.random.default_rng(5))
    b = sensor.read(forces, 100.0, np.random.default_rng(5))
    assert np.array_equal(a, b)
    assert np.allclose(np.round(a[:, 0] / 2.4) * 2.4, a[:, 0])
    assert np.allclose(np.round(a[:, 2] / 3.872) * 3.872, a[:, 2])
    cfg.magnetometer.full_scale_uT = 8000.0
    clipped = FootSensor(cfg).read(forces, 100.0, np.random.default_rng(5))
    assert clipped.max() == 8000.0


def test_cross_talk_is_switchable():
    on = FootSensor(FootSensingConfig(cross_talk=True))
    off = FootSensor(FootSensingConfig(cross_talk=False))
    forces = np.array([[0.0, 700.0]])
    assert not np.allclose(on.true_field_uT(forces)[:, :15], off.true_field_uT(forces)[:, :15])
    assert np.allclose(
        on.true_field_uT(forces)[:, :15], on.true_field_uT(np.array([[0.0, 0.0]]))[:, :15], atol=5.0
    )


# ---- datasets ---------------------------------------------------------------------------


def test_protocols_follow_the_paper():
    instron = instron_force_profile()
    levels = np.unique(instron[np.r_[True, np.diff(instron) == 0]])
    assert levels[0] == 0 and levels[-1] == 700 and np.allclose(np.diff(levels), 25)
    assert np.sum(instron == 350.0) == 200
    assert cyclic_force_profile().max() == pytest.approx(470.0, rel=1e-3)


def test_csv_round_trip_and_bad_files(tmp_path):  # noqa: ANN001
    forces = np.linspace(0, 100, 30)
    ds = Dataset(np.arange(30) * 0.01, forces, synthesize(forces, FootSensingConfig(), 100.0, 0)[:, :15])
    write_csv(ds, tmp_path / "d.csv")
    back = read_csv(tmp_path / "d.csv")
    assert np.allclose(back.channels_uT, ds.channels_uT, atol=1e-3)
    lines = (tmp_path / "d.csv").read_text().splitlines()
    cases = {
        "nan": [lines[0], lines[1].replace(lines[1].split(",")[3], "nan", 1)],
        "text": [lines[0], lines[1].replace(lines[1].split(",")[3], "abc", 1)],
        "channels": [
            lines[0].replace(",m5_z_uT", ""),
            *[",".join(r.split(",")[:-2] + r.split(",")[-1:]) for r in lines[1:3]],
        ],
        "labels": [lines[0].replace("force_N", "load"), lines[1]],
    }
    words = {"nan": ":2: NaN", "text": ":2: 'abc'", "channels": "14 field channels", "labels": "no labels"}
    for name, content in cases.items():
        path = tmp_path / f"{name}.csv"
        path.write_text("\n".join(content) + "\n")
        with pytest.raises(DatasetError, match=words[name]) as err:
            read_csv(path)
        assert str(path) in str(err.value)


def test_eflesh_reader_matches_nearest_label_and_drops_missing():
    folder = eflesh_recordings()[0]
    ds = read_eflesh(folder)
    states = np.loadtxt(folder / "states.csv", delimiter=",")
    assert ds.channels_uT.shape[1] == 15
    assert np.all(ds.force_N != -1) and 0 < len(ds) < 3600
    assert ds.force_N.max() == pytest.approx(states[:, 4].max(), rel=0.01)


def test_an_empty_or_unlabelled_eflesh_recording_is_one_line(tmp_path):
    import shutil

    folder = tmp_path / "rec"
    shutil.copytree(eflesh_recordings()[0], folder)
    states = np.loadtxt(folder / "states.csv", delimiter=",")
    states[:, 4] = -1
    np.savetxt(folder / "states.csv", states, delimiter=",")
    with pytest.raises(DatasetError, match="states.csv: every sensor row's nearest state has force -1"):
        read_eflesh(folder)
    (folder / "sensor.csv").write_text("")
    with pytest.raises(DatasetError, match="sensor.csv: 0 rows, a recording needs at least 1"):
        read_eflesh(folder)


# ---- force estimator --------------------------------------------------------------------


def test_default_recipe_is_the_papers():
    r = ForceModelRecipe()
    assert (r.hidden, r.epochs, r.learning_rate, r.split, r.tare, r.history, r.scale_output) == (
        [64, 32],
        200,
        1e-3,
        (0.70, 0.15, 0.15),
        False,
        0,
        False,
    )


@pytest.mark.slow
def test_numpy_evaluator_equals_torch_and_round_trips(tmp_path):  # noqa: ANN001
    import torch

    forces = instron_force_profile(step_N=100.0, samples_per_level=40)
    ds = Dataset(
        np.arange(forces.size) * 0.01, forces, synthesize(forces, FootSensingConfig(), 100.0, 0)[:, :15]
    )
    x = ds.channels_uT
    for scale_output in (True, False):  # a scaled output is folded back into the last layer
        model, report, net = train_force_model(ds, ForceModelRecipe(epochs=3, scale_output=scale_output))
        with torch.no_grad():
            ref = net(torch.from_numpy(((x - model.mean) / model.scale).astype(np.float32))).numpy()[:, 0]
        assert np.allclose(model(x), ref, rtol=1e-5, atol=1e-3)
    save_model(model, tmp_path / "m")
    loaded = NumpyMLP.load(tmp_path / "m")
    assert np.array_equal(loaded(x), model(x))
    meta = json.loads((tmp_path / "m" / "metadata.json").read_text())
    meta["format_version"] = 99
    (tmp_path / "m" / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFormatError, match="format_version 99"):
        NumpyMLP.load(tmp_path / "m")
    meta["format_version"], meta["channels"] = 1, meta["channels"][:10]
    (tmp_path / "m" / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFormatError, match="channel layout"):
        NumpyMLP.load(tmp_path / "m")
    (tmp_path / "m" / "metadata.json").write_text('{"format_version": ')  # a truncated file
    with pytest.raises(ModelFormatError, match="metadata.json: unreadable"):
        NumpyMLP.load(tmp_path / "m")
    meta["channels"] = loaded.metadata["channels"]
    (tmp_path / "m" / "metadata.json").write_text(json.dumps(meta))
    weights = tmp_path / "m" / "weights.npz"
    weights.write_bytes(weights.read_bytes()[:200])  # a truncated copy
    with pytest.raises(ModelFormatError, match="weights.npz: refused, not an arrays-only .npz"):
        NumpyMLP.load(tmp_path / "m")


@pytest.mark.slow
def test_paper_protocol_on_simulated_data():
    """Instron sequence for training, an independent cyclic test (new session) for evaluation."""
    cfg = FootSensingConfig()
    train_f, test_f = instron_force_profile(), cyclic_force_profile(cycles=2)
    train = Dataset(np.arange(train_f.size) * 0.01, train_f, synthesize(train_f, cfg, 100.0, 0)[:, :15])
    test = Dataset(np.arange(test_f.size) * 0.01, test_f, synthesize(test_f, cfg, 100.0, 1)[:, :15])
    model, report, _ = train_force_model(train, ForceModelRecipe())
    assert report.validation_rmse < 4.85  # the paper's validation RMSE
    cyclic = error_figures(predict(model, test), test.force_N, 470.0)
    assert cyclic["rmse_pct_full_scale"] < 4.59 * 1.5  # the paper: 4.59 % FS


def held_out_pct_by_recipe(train_index: int) -> dict[str, float]:
    """One direction of leave-one-session-out (train on recording `train_index`, test on the
    other): % FS RMSE of the paper recipe, tared, and the named cross-session recipe."""
    from sensing.sensing_config import NAMED_RECIPES

    sessions = [read_eflesh(p) for p in eflesh_recordings()]
    train, test = sessions[train_index], sessions[1 - train_index]
    recipes = {
        "paper": ForceModelRecipe(),
        "paper + tare": ForceModelRecipe(tare=True),
        "cross-session": NAMED_RECIPES["cross-session"],
    }
    pct = {}
    for name, recipe in recipes.items():
        model, _, _ = train_force_model(train, recipe)
        figures = error_figures(predict(model, test), test.force_N, test.force_N.max())
        pct[name] = figures["rmse_pct_full_scale"]
    return pct


@pytest.mark.slow
def test_cross_session_on_real_eflesh_data():
    """Both directions; the tared paper recipe and the named cross-session recipe are never
    worse than the paper's without tare (README's table). The two directions train in two
    processes (each network trains on one thread), which halves the test's minute and a half."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        directions = list(pool.map(held_out_pct_by_recipe, [0, 1]))
    for pct in directions:
        assert pct["paper"] < 3.0  # measured 2.15 and 2.62 % (README)
        assert pct["paper + tare"] <= pct["paper"]
        assert pct["cross-session"] <= pct["paper"]


# ---- stance classifier and pipeline -----------------------------------------------------

TABLE_I = [  # posture, rearfoot N, forefoot N (paper Table I, in the project's force order)
    ("heel-strike", 597.88, 0.00),
    ("foot-flat", 346.09, 259.06),
    ("dorsiflexion", 288.90, 319.88),
    ("toe-off", 0.00, 626.78),
]


@pytest.mark.parametrize("posture, rear, fore", TABLE_I)
def test_table_one_classifies_as_the_paper(posture, rear, fore):
    assert Stance(int(classify(rear, fore, StanceConfig()))).label == posture
    assert StanceTracker(StanceConfig()).update(rear, fore).label == posture


def test_classifier_equals_the_share_rule_on_random_forces():
    """Against an independent statement of the rule: fore share of the clamped total, the
    thresholds belonging to the label above, unloaded while the total is below contact_N."""
    cfg = StanceConfig()
    rng = np.random.default_rng(3)
    rear, fore = rng.uniform(-30, 700, 20_000), rng.uniform(-30, 700, 20_000)
    fore[:50] = rear[:50] * 0.15 / 0.85  # exactly on the heel-strike edge
    r, f = np.maximum(rear, 0), np.maximum(fore, 0)
    share = np.divide(f, r + f, out=np.zeros_like(r), where=r + f > 0)
    expected = np.select([rear + fore < 50, share < 0.15, share < 0.5, share < 0.85], [0, 1, 2, 3], 4)
    assert np.array_equal(classify(rear, fore, cfg), expected)
    assert classify(rear.reshape(100, 200), fore.reshape(100, 200), cfg).shape == (100, 200)


def test_one_foot_loaded_detector():
    from sensing.stance import foot_loaded

    assert foot_loaded(25.0, 25.0, 50.0) and not foot_loaded(25.0, 24.9, 50.0)
    assert not foot_loaded(-10.0, 55.0, 50.0)  # the total as estimated, as the env has always used
    assert np.array_equal(foot_loaded(np.array([10.0, 60.0]), np.array([39.0, -5.0]), 50.0), [False, True])
    assert classify(-10.0, 55.0, StanceConfig()) == Stance.NO_CONTACT


def test_no_contact_and_debouncing():
    cfg = StanceConfig(debounce_samples=3)
    assert classify(10.0, 5.0, cfg) == Stance.NO_CONTACT
    tracker = StanceTracker(cfg)
    labels = [tracker.update(600.0, 0.0) for _ in range(3)]
    assert labels[-1] == Stance.HEEL_STRIKE
    assert tracker.update(0.0, 626.0) == Stance.HEEL_STRIKE  # one noisy sample does not flip it
    assert tracker.update(600.0, 0.0) == Stance.HEEL_STRIKE


@pytest.mark.slow
def test_pipeline_forces_stance_and_faults():
    cfg = FootSensingConfig()
    forces = np.column_stack([instron_force_profile(step_N=50, samples_per_level=80)] * 2)
    raw = synthesize(forces, cfg, 100.0, 0)
    rear, _, _ = train_force_model(Dataset(np.zeros(len(raw)), forces[:, 0], raw[:, :15]), ForceModelRecipe())
    fore, _, _ = train_force_model(Dataset(np.zeros(len(raw)), forces[:, 1], raw[:, 15:]), ForceModelRecipe())
    pipe = SensingPipeline(rear, fore, StanceConfig())
    est = pipe.forces(raw)
    assert est.shape == (len(raw), 2)
    assert np.sqrt(np.mean((est - forces) ** 2)) < 25.0
    result = pipe.process(raw[-1])
    assert result.stance in (Stance.FOOT_FLAT, Stance.DORSIFLEXION) and not result.faults
    frame = raw[-1].copy()
    frame[4] = cfg.magnetometer.full_scale_uT
    assert any("saturated channels [4]" in f for f in pipe.process(frame).faults)
    for _ in range(60):
        faults = pipe.process(raw[-1]).faults
    assert any("stuck" in f for f in faults)


def test_stance_thresholds_must_increase():
    with pytest.raises(ValueError, match="must increase"):
        StanceConfig(heel_strike_max_fore_share=0.6)


# ---- tare, re-zeroing, sessions ----------------------------------------------------------


def _linear_model(gain_N_per_uT: float, rest_uT: np.ndarray, tare: bool) -> NumpyMLP:
    """A one-layer 'network': force = gain x (z of magnetometer 1 - its rest value)."""
    w = np.zeros((15, 1))
    w[2, 0] = gain_N_per_uT
    meta = {"recipe": {"tare": tare}, "rest_field_uT": rest_uT.tolist()}
    mean = np.zeros(15) if tare else rest_uT.copy()
    return NumpyMLP([w], [np.zeros(1)], mean, np.ones(15), meta)


def test_session_references_are_the_median_of_unloaded_samples():
    from sensing.tare import TareError, session_references

    rng = np.random.default_rng(0)
    x = rng.normal(0, 1, (100, 15))
    labels = np.ones(100)
    labels[:20] = labels[50:55] = labels[90:] = 0.0  # unloaded samples spread over session 1
    session = np.r_[np.zeros(50), np.ones(50)].astype(int)
    ref = session_references(x, labels, session, 0.0)
    assert np.allclose(ref[0], np.median(x[:20], axis=0))
    assert np.allclose(ref[60], np.median(x[np.r_[50:55, 90:100]], axis=0)) and np.allclose(ref[60], ref[99])
    labels[:] = 1
    labels[:10] = 0  # session 1 has none left
    with pytest.raises(TareError, match="session 1: no sample labelled unloaded"):
        session_references(x, labels, session, 0.0)


def test_rezero_filter_is_the_documented_low_pass():
    """After settle_s of no-contact, ref_n = x + (ref_0 - x) (1 - a)^n, a = dt / (tau + dt)."""
    from sensing.sensing_config import TareConfig
    from sensing.tare import ReferenceField

    cfg = TareConfig(settle_s=0.05, tau_s=0.5)
    ref = ReferenceField(cfg, 0.01, np.zeros(3))
    x = np.array([10.0, -20.0, 5.0])
    assert not ref.update(x, unloaded=False)
    moved = [ref.update(x, unloaded=True) for _ in range(25)]
    assert moved.count(False) == 5  # the settle time: 5 frames of 10 ms
    a = 0.01 / 0.51
    assert np.allclose(ref.reference_uT, x * (1 - (1 - a) ** 20))
    before = ref.reference_uT.copy()
    ref.update(x + 100.0, unloaded=False)  # stance holds the reference
    assert np.array_equal(ref.reference_uT, before) and ref.unloaded_frames == 0


def test_pipeline_fused_frames_equal_the_two_models_and_the_batch_path():
    rng = np.random.default_rng(1)

    def net(seed: int) -> NumpyMLP:
        r = np.random.default_rng(seed)
        sizes = [15, 16, 8, 1]
        return NumpyMLP(
            [r.normal(0, 0.3, (a, b)) for a, b in zip(sizes, sizes[1:])],
            [r.normal(0, 0.3, b) for b in sizes[1:]],
            r.normal(5000, 100, 15), r.uniform(50, 150, 15),
            {"recipe": {"tare": False}, "rest_field_uT": r.normal(5000, 100, 15).tolist()},
        )

    rear, fore = net(2), net(3)
    pipe = SensingPipeline(rear, fore, StanceConfig())
    frames = rng.normal(5000, 300, (50, 30))
    streamed, _ = pipe.fresh().stream(frames)
    expected = np.column_stack([rear(frames[:, :15]), fore(frames[:, 15:])])  # reference = rest
    assert np.allclose(streamed[:1], expected[:1], atol=1e-9)
    assert np.allclose(pipe.forces(frames), expected, atol=1e-9)


def test_tare_removes_a_session_offset_and_refuses_a_loaded_or_moving_foot():
    from sensing.sensing_config import TareConfig
    from sensing.tare import TareError

    rest = np.full(15, 9000.0)
    rear, fore = _linear_model(0.5, rest, tare=True), _linear_model(0.5, rest, tare=True)
    pipe = SensingPipeline(rear, fore, StanceConfig(), TareConfig(max_rest_force_N=150.0))
    assert pipe.needs_tare
    with pytest.raises(TareError, match="take a tare first"):
        pipe.process(np.tile(rest, 2))
    rng = np.random.default_rng(0)
    offset = np.tile(rest, 2) + 40.0  # this session's rest: 40 uT above the training rest
    pipe.tare(offset + rng.normal(0, 3, (200, 30)))
    assert abs(pipe.process(offset).force_rear_N) < 1.0
    loaded = offset.copy()
    loaded[2] += 400.0  # 200 N on the rearfoot
    assert pipe.forces(loaded)[0] == pytest.approx(200.0, abs=1.0)
    with pytest.raises(TareError, match="not unloaded .*rear 220 N, fore 20 N"):
        pipe.fresh().tare(loaded + rng.normal(0, 3, (200, 30)))
    moving = offset + np.linspace(0, 300, 200)[:, None]
    with pytest.raises(TareError, match="not at rest"):
        pipe.fresh().tare(moving)


def test_a_session_read_in_parts_is_the_session_read_at_once():
    """Hysteresis, creep, drift and temperature carry over from one read to the next."""
    from sensing.magnetometer import SensorSession

    cfg = FootSensingConfig()
    m = cfg.magnetometer
    m.noise_xy_uT = m.noise_z_uT = m.drift_uT_per_sqrt_s = 0.0
    m.drift_uT_per_s, m.temperature_swing_degC, m.temperature_period_s = 1.0, 3.0, 20.0
    cfg.lattice.creep_fraction = 0.05
    forces = np.column_stack([np.abs(np.sin(np.arange(600) / 40.0)) * 600.0, np.zeros(600)])
    whole = SensorSession(FootSensor(cfg), 100.0, np.random.default_rng(9)).read(forces)
    parts = SensorSession(FootSensor(cfg), 100.0, np.random.default_rng(9))
    pieces = np.concatenate([parts.read(forces[:250]), parts.read(forces[250:251]), parts.read(forces[251:])])
    assert np.array_equal(whole, pieces)


def test_creep_follows_a_sustained_load_with_its_time_constant():
    cfg = LatticeConfig(creep_fraction=0.1, creep_tau_s=1.0, hysteresis_fraction=0.0)
    lat = Lattice(cfg)
    force = np.full(301, 400.0)
    d = lat.compression_with_hysteresis_mm(force, dt_s=0.01)
    elastic = lat.compression_mm(400.0)
    assert d[0] == pytest.approx(elastic * (1 + 0.1 * 0.01 / 1.01))
    assert (d[100] - elastic) / (0.1 * elastic) == pytest.approx(1 - np.exp(-1), abs=0.01)  # one tau
    assert d[-1] < elastic * 1.1


@pytest.mark.slow
def test_gait_protocol_walk_rezeroing_bounds_the_error_that_drift_grows():
    """200 strides, one session, steady drift + a 5 degC temperature swing + creep: with
    re-zeroing in swing the last 20 strides' force RMSE stays within 1.2x of the first 20's
    and the stance labels agree with the true forces' on >= 98 % of steps; with the tare alone
    the error grows many times over."""
    from agents.project_config import load_config
    from ankle.sensing_protocols import walk, walk_foot
    from envs.force_sensing import default_force_models
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML)  # the paper recipe's models (`ankle sensing walk`'s, cached once)
    models = default_force_models(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    result = walk(cfg, models, walk_foot(cfg.sensing.foot, 0.5, 5.0, 0.02), 200, 0)
    assert result.ratio(result.rmse_rezero_N) <= 1.2
    assert result.ratio(result.rmse_fixed_N) > 5.0
    assert result.stance_agreement_rezero >= 0.98
    assert result.stance_agreement_fixed < result.stance_agreement_rezero


def test_one_foot_loaded_setting_fills_the_phase_threshold_that_the_observation_reads():
    from agents.project_config import load_config
    from configs.schema import ConfigError
    from envs.observation import ObservationParams
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML, ["sensing.stance.contact_N=65"])
    assert cfg.controllers.phase_estimate.heel_strike_N == 65.0
    again = type(cfg)(**cfg.model_dump(mode="json"))  # a bundle's saved config loads back
    assert again.controllers.phase_estimate.heel_strike_N == 65.0
    # the observation's heel-strike clock has no threshold of its own: it reads the phase's
    assert not any("heel_strike" in name for name in ObservationParams._fields)
    with pytest.raises(ConfigError, match="unknown key 'env.observation.heel_strike_threshold_N'"):
        load_config(PAPER_YAML, ["env.observation.heel_strike_threshold_N=70"])
    with pytest.raises(ConfigError, match="controllers.phase_estimate.heel_strike_N=70"):
        load_config(PAPER_YAML, ["controllers.phase_estimate.heel_strike_N=70"])
    # derived, never a copy: it follows an assignment of contact_N, and is refused one of its own
    cfg.sensing.stance.contact_N = 80.0
    assert cfg.controllers.phase_estimate.heel_strike_N == 80.0
    assert cfg == load_config(PAPER_YAML, ["sensing.stance.contact_N=80"])
    with pytest.raises(ConfigError, match="heel_strike_N=60: derived from sensing.stance.contact_N"):
        cfg.controllers.phase_estimate.heel_strike_N = 60.0
    assert cfg.controllers.phase_estimate.heel_strike_N == 80.0  # the assignment undone


def test_an_assignment_is_checked_across_the_whole_configuration_and_undone_if_it_fails():
    from agents.project_config import load_config
    from configs.schema import ConfigError
    from envs.env_config import ActionConfig
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML)
    with pytest.raises(ConfigError, match="residual_weight_per_deg=0.1: a cost of the correction .* needs"):
        cfg.env.reward.residual_weight_per_deg = 0.1  # EnvConfig's check, from a section below it
    assert cfg.env.reward.residual_weight_per_deg == 0.0 and cfg == load_config(PAPER_YAML)
    cfg.env.action = ActionConfig(mode="residual")  # a new section is watched too
    cfg.env.reward.residual_weight_per_deg = 0.1
    with pytest.raises(ConfigError, match="needs action.mode=residual"):
        cfg.env.action.mode = "absolute"
    assert cfg.env.action.mode == "residual"


# ---- history window (causal) -------------------------------------------------------------


def test_previous_frames_are_the_stream_before_each_frame_clamped_at_session_starts():
    from sensing.datasets import previous_frames

    frames = np.arange(7, dtype=float)[:, None] * np.ones((1, 2))
    session = np.array([0, 0, 0, 0, 5, 5, 5])
    prev = previous_frames(frames, 3, session)
    expected = []  # by hand: frame t - j, never before its session's first frame
    for t in range(7):
        first = 0 if t < 4 else 4
        expected.append([max(t - j, first) for j in (1, 2, 3)])
    assert prev.shape == (7, 3, 2) and np.array_equal(prev[:, :, 0], np.array(expected, dtype=float))
    ds = Dataset(np.arange(7.0), np.zeros(7), np.repeat(frames, 15, axis=1)[:, :15], session)
    assert np.array_equal(ds.previous_uT[:, :3, 0], prev[:, :, 0])
    both = Dataset.concatenate([ds, ds])
    assert np.array_equal(both.previous_uT[7:], ds.previous_uT)  # each part keeps its own stream


def test_eflesh_history_is_the_sensors_own_stream_with_unlabelled_frames():
    folder = eflesh_recordings()[0]
    raw = np.loadtxt(folder / "sensor.csv", delimiter=",")
    ds = read_eflesh(folder)
    rows = [int(np.argmin(np.abs(raw[:, 0] - (raw[0, 0] + t)))) for t in ds.time_s[:50]]
    rows = [r for r in rows if r >= 3]
    assert len(rows) > 20
    for r in rows:
        k = int(np.flatnonzero(np.isclose(ds.channels_uT, raw[r, 1:]).all(axis=1))[0])
        assert np.array_equal(ds.previous_uT[k, :3], raw[[r - 1, r - 2, r - 3], 1:])
    # labelled samples are every other sensor row here: the previous frame is mostly unlabelled
    assert np.mean(np.diff(rows) >= 2) > 0.5


def _history_net(seed: int, history: int) -> NumpyMLP:
    r = np.random.default_rng(seed)
    sizes = [15 * (history + 1), 16, 8, 1]
    return NumpyMLP(
        [r.normal(0, 0.3, (a, b)) for a, b in zip(sizes, sizes[1:])],
        [r.normal(0, 0.3, b) for b in sizes[1:]],
        r.normal(5000, 100, sizes[0]), r.uniform(50, 150, sizes[0]),
        {
            "format_version": 3,
            "channels": CHANNEL_NAMES,
            "recipe": {"tare": False, "history": history},
            "rest_field_uT": r.normal(5000, 100, 15).tolist(),
        },
    )


def test_pipeline_keeps_the_history_window_itself(tmp_path):  # noqa: ANN001
    """Frame by frame, the pipeline's forces equal the models on the stacked window
    [x(t), x(t-1), x(t-2)] (first frame repeating), fused or not, batch or stream; a saved
    history model loads with its window and a wrong input count is refused."""
    rng = np.random.default_rng(4)
    rear, fore = _history_net(5, 2), _history_net(6, 2)
    frames = rng.normal(5000, 300, (40, 30))
    padded = np.vstack([frames[:1], frames[:1], frames])
    window = np.stack([padded[2:], padded[1:-1], padded[:-2]], axis=1)  # (40, 3, 30), by hand
    expected = np.column_stack(
        [rear(window[:, :, :15].reshape(40, -1)), fore(window[:, :, 15:].reshape(40, -1))]
    )
    from sensing.sensing_config import TareConfig

    still = TareConfig(rezero=False)  # the reference holds: forces depend on the window only
    pipe = SensingPipeline(rear, fore, StanceConfig(), still)
    streamed, _ = pipe.fresh().stream(frames)
    assert np.allclose(streamed, expected, atol=1e-9)
    assert np.allclose(pipe.forces(frames), expected, atol=1e-9)
    deeper = _history_net(7, 2)
    deeper.weights.insert(1, np.eye(16))
    deeper.biases.insert(1, np.zeros(16))  # other depth: not fused, the two-model path
    expected_deep = deeper(window[:, :, 15:].reshape(40, -1))
    unfused, _ = SensingPipeline(rear, deeper, StanceConfig(), still).stream(frames)
    assert np.allclose(unfused[:, 1], expected_deep, atol=1e-9)
    save_model(rear, tmp_path / "rear")
    assert NumpyMLP.load(tmp_path / "rear").history == 2
    with pytest.raises(ValueError, match="same history"):
        SensingPipeline(rear, _history_net(8, 1), StanceConfig())
    meta = json.loads((tmp_path / "rear" / "metadata.json").read_text())
    meta["recipe"]["history"] = 1
    (tmp_path / "rear" / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFormatError, match="45 inputs, but a history of 1 frames needs 30"):
        NumpyMLP.load(tmp_path / "rear")


@pytest.mark.slow
def test_history_window_absorbs_a_known_label_lag():
    """Labels recorded 3 frames after the field they belong to (as the eFlesh labels lag theirs):
    one frame cannot know the force 3 frames ago on a fast load, a causal window of 3 can."""
    rng = np.random.default_rng(0)
    knots = rng.uniform(0.0, 600.0, 120)
    force = np.interp(np.arange(1200) / 10.0, np.arange(120), knots)  # a new level every 10 frames
    channels = synthesize(force, FootSensingConfig(), 100.0, 0)[:, :15]
    lag = 3
    labels = np.r_[np.zeros(lag), force[:-lag]]  # label t = the force of frame t - lag
    errors = {}
    for name, y, history in (("lagged", labels, 0), ("window", labels, lag), ("aligned", force, 0)):
        recipe = ForceModelRecipe(hidden=[32, 16], epochs=400, history=history, split=(0.8, 0.1, 0.1))
        _, report, _ = train_force_model(Dataset(np.arange(1200) * 0.01, y, channels), recipe)
        errors[name] = report.validation_rmse
    assert errors["lagged"] > 2.0 * errors["window"]  # the window absorbs the lag ...
    assert errors["window"] < 1.5 * errors["aligned"]  # ... about as well as aligned labels


def test_relative_swing_finds_a_lifted_swing_and_not_stance_or_standing():
    """An offset of +200 N lifts the swing reading above the 50 N contact threshold: swing is
    still found near the stride's own minimum (after the window fills), never in stance, and
    never on a foot standing still; with a band of 0 (the default) the gate is off."""
    from sensing.sensing_config import TareConfig
    from sensing.tare import RelativeSwing

    dt = 0.01
    pct = (np.arange(1100) * dt / 1.1) % 1.0
    walking = np.where(pct < 0.6, 800.0 * np.sin(np.pi * pct / 0.6) + 100.0, 0.0) + 200.0
    on = TareConfig(swing_band_N=80.0)
    gate = RelativeSwing(on, dt)
    swing = np.array([gate.update(v) for v in walking])
    filled = int(round(on.swing_window_s / dt))
    assert not swing[:filled - 1].any()
    assert swing[filled:][pct[filled:] >= 0.6].all() and not swing[filled:][pct[filled:] < 0.6].any()
    standing = RelativeSwing(on, dt)
    rng = np.random.default_rng(0)
    assert not any(standing.update(v) for v in 700.0 + rng.normal(0, 20, 500))
    off = RelativeSwing(TareConfig(), dt)  # the default: off
    assert not any(off.update(v) for v in walking)
    lost = RelativeSwing(on, dt)
    values = walking.copy()
    values[filled + 50] = np.nan  # a lost frame: no decision while it is in the window
    decided = np.array([lost.update(v) for v in values])
    assert not decided[filled + 50: filled + 50 + filled].any()


@pytest.mark.slow
def test_rezeroing_takes_over_from_an_offset_that_lifts_the_swing_above_contact():
    """No tare and a session offset several times the usual (the models read the raw field
    against the training rest): the classifier's no-contact alone may never come, and with it
    no re-zeroing; swing read against the stride's own minimum re-zeroes within a few strides."""
    from agents.project_config import load_config
    from ankle.sensing_protocols import gait_forces
    from envs.force_sensing import default_force_models
    from sensing.magnetometer import FootSensor, SensorSession
    from sensing.pipeline import SensingPipeline
    from tests.conftest import PAPER_YAML

    cfg = load_config(PAPER_YAML)
    models = default_force_models(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    rate = cfg.sensing.sample_rate_hz
    forces, bounds = gait_forces(cfg, 30, 3, rate)
    foot = cfg.sensing.foot.model_copy(deep=True)
    foot.magnetometer.session_offset_uT = 150.0
    frames = SensorSession(FootSensor(foot), rate, np.random.default_rng(4)).read(forces)
    swing = forces.sum(axis=1) == 0.0
    late = np.arange(len(forces)) >= bounds[20]
    swing_error_N = {}
    for band in (80.0, 0.0):
        tare = cfg.sensing.tare.model_copy(update={"swing_band_N": band})
        pipeline = SensingPipeline.load(
            models / "rear", models / "fore", cfg.sensing.stance, tare, rate,
            foot.magnetometer.full_scale_uT,
        )
        estimate, _ = pipeline.stream(frames)
        swing_error_N[band] = float(np.sqrt(np.mean(estimate.sum(axis=1)[swing & late] ** 2)))
    assert swing_error_N[80.0] < 30.0
    assert swing_error_N[0.0] > 3 * swing_error_N[80.0]
