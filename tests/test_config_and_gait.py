"""Configuration validation and the gait input, including bad CSVs."""

from __future__ import annotations

import numpy as np
import pytest

from agents.cli import main
from agents.config import ConfigError, load_config
from envs.config import GaitConfig
from envs.gait import GaitModel
from sensing.tables import CsvFormatError
from tests.conftest import PAPER_YAML


def test_override_sets_a_nested_value():
    cfg = load_config(PAPER_YAML, ["ankle.inertia_kg_m2=0.02", "ankle.end_stops.enabled=false"])
    assert cfg.ankle.inertia_kg_m2 == 0.02 and cfg.ankle.end_stops.enabled is False


@pytest.mark.parametrize(
    "override, words",
    [
        ("ankle.inertia_kgm2=0.02", ["unknown key", "ankle.inertia_kgm2", "inertia_kg_m2"]),
        ("ankle.inertia_kg_m2=heavy", ["ankle.inertia_kg_m2", "'heavy'", "number"]),
        ("ankle.inertia_kg_m2=-1", ["ankle.inertia_kg_m2", "-1", "greater than 0"]),
        ("gait.task=Jog", ["gait.task", "'Jog'", "Natural"]),
    ],
)
def test_bad_values_fail_with_one_line_naming_key_value_and_rule(override, words, capsys):  # noqa: ANN001
    with pytest.raises(ConfigError) as err:
        load_config(PAPER_YAML, [override])
    message = str(err.value)
    assert "\n" not in message
    for w in words:
        assert w in message
    assert main(["simulate", "--set", override, "--out", "/tmp/never"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_speed_interpolates_between_classes_and_rejects_out_of_range():
    model = GaitModel(GaitConfig())
    lo, hi = model.speed_range_m_s
    assert 0.8 < lo < 0.9 and 1.9 < hi < 2.0  # XS 0.84 .. L 1.97 m/s (data README)
    slow, fast = model.curves_at(lo), model.curves_at(hi)
    mid = model.curves_at(0.5 * (lo + hi))
    assert fast.stride_time_s < mid.stride_time_s < slow.stride_time_s
    with pytest.raises(ValueError, match="gait.walking_speed_m_s=3.5"):
        GaitModel(GaitConfig(walking_speed_m_s=3.5))


def test_strides_scale_with_mass_and_vary_under_a_seed():
    model = GaitModel(GaitConfig(stride_variability=1.0))
    a = model.sample_stride(np.random.default_rng(3), body_mass_kg=60.0)
    b = model.sample_stride(np.random.default_rng(3), body_mass_kg=60.0)
    c = model.sample_stride(np.random.default_rng(4), body_mass_kg=60.0)
    assert np.array_equal(a.tau_ext_Nm, b.tau_ext_Nm) and a.duration_s == b.duration_s
    assert not np.array_equal(a.tau_ext_Nm, c.tau_ext_Nm)
    nominal = GaitModel(GaitConfig())
    light = nominal.sample_stride(np.random.default_rng(0), body_mass_kg=50.0)
    heavy = nominal.sample_stride(np.random.default_rng(0), body_mass_kg=100.0)
    assert heavy.tau_ext_Nm.max() == pytest.approx(2 * light.tau_ext_Nm.max())
    # the lever rule keeps the two plantar forces summing to the vertical force
    assert np.allclose(heavy.force_rear_N + heavy.force_fore_N, heavy.force_vertical_N)
    assert heavy.force_rear_N[2] > heavy.force_fore_N[2]  # heel first
    assert heavy.force_fore_N[55] > heavy.force_rear_N[55]  # forefoot at push-off


def test_user_torque_and_reference_csvs(tmp_path):  # noqa: ANN001
    pct = np.linspace(0, 100, 21)
    (tmp_path / "tau.csv").write_text(
        "gait_pct,torque_Nm\n" + "\n".join(f"{p},{50 * np.sin(np.pi * p / 60) if p < 60 else 0}" for p in pct)
    )
    (tmp_path / "ref.csv").write_text("gait_pct,angle_deg\n" + "\n".join(f"{p},{p / 10}" for p in pct))
    model = GaitModel(GaitConfig(torque_csv=tmp_path / "tau.csv", torque_unit="Nm",
                                 reference_csv=tmp_path / "ref.csv"))
    stride = model.sample_stride(np.random.default_rng(0))
    assert stride.tau_ext_Nm.max() == pytest.approx(50.0, rel=0.02)
    assert stride.theta_ref_deg[100] == pytest.approx(10.0)


@pytest.mark.parametrize(
    "text, words",
    [
        ("gait_pct,torque\n0,1\n100,2\n", ["missing column", "torque_Nm_per_kg"]),
        ("gait_pct,torque_Nm_per_kg\n0,1\n50,abc\n100,2\n", [":3:", "'abc'", "not a number"]),
        ("gait_pct,torque_Nm_per_kg\n0,1\n50,2\n", ["covers 0..50", "0..100"]),
        ("gait_pct,torque_Nm_per_kg\n0,1\n50\n100,2\n", [":3:", "1 cells"]),
    ],
)
def test_malformed_csv_names_file_line_and_problem(tmp_path, text, words):  # noqa: ANN001
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(CsvFormatError) as err:
        GaitModel(GaitConfig(torque_csv=path))
    assert str(path) in str(err.value)
    for w in words:
        assert w in str(err.value)
