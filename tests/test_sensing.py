"""Sensing stack: magnetometer simulator, datasets, force MLP, stance classifier, pipeline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sensing.config import FootSensingConfig, ForceModelRecipe, LatticeConfig, StanceConfig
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
from sensing.magnetometer import FootSensor, Lattice
from sensing.pipeline import SensingPipeline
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


# ---- force estimator --------------------------------------------------------------------


def test_default_recipe_is_the_papers():
    r = ForceModelRecipe()
    assert (r.hidden, r.epochs, r.learning_rate, r.split, r.tare) == (
        [64, 32],
        200,
        1e-3,
        (0.70, 0.15, 0.15),
        False,
    )


def test_numpy_evaluator_equals_torch_and_round_trips(tmp_path):  # noqa: ANN001
    import torch

    forces = instron_force_profile(step_N=100.0, samples_per_level=40)
    ds = Dataset(
        np.arange(forces.size) * 0.01, forces, synthesize(forces, FootSensingConfig(), 100.0, 0)[:, :15]
    )
    model, report, net = train_force_model(ds, ForceModelRecipe(epochs=3))
    x = ds.channels_uT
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


def test_cross_session_on_real_eflesh_data():
    first, second = (read_eflesh(p) for p in eflesh_recordings())
    model, _, _ = train_force_model(first, ForceModelRecipe())
    figures = error_figures(predict(model, second), second.force_N, second.force_N.max())
    assert figures["rmse_pct_full_scale"] < 3.0  # measured 2.15 % (README)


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
    thresholds belonging to the label above, unloaded below contact_N."""
    cfg = StanceConfig()
    rng = np.random.default_rng(3)
    rear, fore = rng.uniform(-30, 700, 20_000), rng.uniform(-30, 700, 20_000)
    fore[:50] = rear[:50] * 0.15 / 0.85  # exactly on the heel-strike edge
    r, f = np.maximum(rear, 0), np.maximum(fore, 0)
    share = np.divide(f, r + f, out=np.zeros_like(r), where=r + f > 0)
    expected = np.select([r + f < 50, share < 0.15, share < 0.5, share < 0.85], [0, 1, 2, 3], 4)
    assert np.array_equal(classify(rear, fore, cfg), expected)
    assert classify(rear.reshape(100, 200), fore.reshape(100, 200), cfg).shape == (100, 200)


def test_one_foot_loaded_detector():
    from sensing.stance import foot_loaded

    assert foot_loaded(25.0, 25.0, 50.0) and not foot_loaded(25.0, 24.9, 50.0)
    assert not foot_loaded(-100.0, 49.0, 50.0)  # a negative estimate does not cancel a load
    assert np.array_equal(foot_loaded(np.array([10.0, 60.0]), np.array([39.0, -5.0]), 50.0), [False, True])


def test_no_contact_and_debouncing():
    cfg = StanceConfig(debounce_samples=3)
    assert classify(10.0, 5.0, cfg) == Stance.NO_CONTACT
    tracker = StanceTracker(cfg)
    labels = [tracker.update(600.0, 0.0) for _ in range(3)]
    assert labels[-1] == Stance.HEEL_STRIKE
    assert tracker.update(0.0, 626.0) == Stance.HEEL_STRIKE  # one noisy sample does not flip it
    assert tracker.update(600.0, 0.0) == Stance.HEEL_STRIKE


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
