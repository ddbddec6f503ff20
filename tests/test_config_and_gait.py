"""Configuration validation and the gait input, including bad CSVs."""

from __future__ import annotations

import numpy as np
import pytest

from agents.project_config import ProjectConfig, load_config
from agents.train_config import TrainConfig
from ankle.cli import main
from configs.schema import MAX_REPR_CHARS, ConfigError
from envs.env_config import GaitConfig
from envs.gait import GaitModel
from envs.scenario_sets import ScenarioSet
from hardware.hardware_config import HardwareConfig
from sensing.tables import CsvFormatError, read_numeric_csv
from tests.conftest import PAPER_YAML, ROOT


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
def test_bad_values_fail_with_one_line_naming_key_value_and_rule(override, words, capsys, tmp_path):
    with pytest.raises(ConfigError) as err:
        load_config(PAPER_YAML, [override])
    message = str(err.value)
    assert "\n" not in message
    for w in words:
        assert w in message
    assert main(["simulate", "--set", override, "--out", str(tmp_path / "never")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "never").exists()


def _alias_bomb() -> str:
    """The billion-laughs shape: nine levels of nine aliases each (~470 bytes, 9^9 strings)."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "text, words",
    [
        (_alias_bomb(), ["line 2", "aliases"]),
        ("seed: " + "[" * 5000 + "]" * 5000 + "\n", ["nested deeper than"]),
        ("seed: " + "9" * 5000 + "\n", ["integer of 5000 digits"]),
        ("ankle: {inertia_kg_m2: .inf}\n", ["ankle.inertia_kg_m2=inf", "finite"]),
        ("ankle: {inertia_kg_m2: .nan}\n", ["ankle.inertia_kg_m2=nan", "finite"]),
        ("env: {randomisation: {body_mass_kg: [110, 50]}}\n",
         ["env.randomisation.body_mass_kg=[110.0, 50.0]", "low must not exceed high"]),
        ("gait: {body_mass_kg: [" + ",".join(["1"] * 2_000) + "]}\n", ["gait.body_mass_kg=[1, 1,", "..."]),
        ("ankle: {link_a_m: " + "'" + "x" * 10_000 + "'}\n", ["ankle.link_a_m='xxx", "..."]),
        ("ankle: [1, 2\n", ["not valid YAML", "line"]),
    ],
)
def test_hostile_yaml_fails_fast_with_one_bounded_line(tmp_path, capsys, text, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    message = str(err.value)
    assert "\n" not in message and len(message) < len(str(path)) + 200, message
    for w in words:
        assert w in message
    assert main(["simulate", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_alias_bomb_is_small_and_refused_in_overrides_too():
    assert len(_alias_bomb()) < 480
    with pytest.raises(ConfigError, match="aliases"):
        load_config(None, ["seed=[&a 1, *a]"])


def test_hostile_inputs_fail_in_well_under_a_second_and_quotes_are_not_nesting(tmp_path):
    import tracemalloc

    from configs.schema import safe_load_yaml

    # unguarded: the bomb took 56 s and 2.4 GB; 50,000 brackets take minutes in PyYAML's scanner.
    # The mechanism, not a timer: each is refused by its own guard, before it is expanded
    for text, guard in ((_alias_bomb(), "YAML aliases"), ("seed: " + "[" * 50_000 + "]" * 50_000,
                                                         "nested deeper than 32 levels")):
        tracemalloc.start()
        with pytest.raises(ConfigError, match=guard):
            safe_load_yaml(text, "x")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < 20e6, peak
    quoted = "a: '" + "[" * 100 + "'  # " + "[" * 40 + "\nb: 1\n"
    assert safe_load_yaml(quoted, "x")["b"] == 1
    block = "".join("  " * i + f"k{i}:\n" for i in range(40))
    with pytest.raises(ConfigError, match="line 32: nested deeper than 32"):
        safe_load_yaml(block, "x")


@pytest.mark.parametrize("text", ["x: 1:40", "x: 1:40.5", "x: [0, 12:30:00]"])
def test_a_yaml_base_60_number_is_refused_not_read_as_a_number(text):
    """YAML 1.1 reads an unquoted 1:40 as 100 (base 60)."""
    from configs.schema import safe_load_yaml

    with pytest.raises(ConfigError, match=r"line 1: .*is a base-60 number in YAML 1.1 \(1:40 reads as 100"):
        safe_load_yaml(text, "x")
    assert safe_load_yaml("x: '1:40'", "x") == {"x": "1:40"}
    with pytest.raises(ConfigError, match="base-60"):
        load_config(None, ["ankle.inertia_kg_m2=1:40"])


@pytest.mark.parametrize(
    "model, text, words",
    [
        (HardwareConfig, "safety: {watchdog_s: .inf}", ["safety.watchdog_s=inf", "finite"]),
        (HardwareConfig, "safety: {max_rate_deg_per_s: .inf}", ["safety.max_rate_deg_per_s=inf"]),
        (HardwareConfig, "sensor: {max_field_uT: .inf}", ["sensor.max_field_uT=inf"]),
        (HardwareConfig, "sensor: {temperature_range_degC: [200, -200]}",
         ["sensor.temperature_range_degC=[200.0, -200.0]", "low must not exceed high"]),
        (TrainConfig, "hyperparameters: {learning_rate: .inf}", ["hyperparameters.learning_rate", "finite"]),
        (ProjectConfig, "sensing: {foot: {magnetometer: {noise_xy_uT: .inf}}}",
         ["sensing.foot.magnetometer.noise_xy_uT=inf", "finite"]),
        (ScenarioSet, "randomisation: {force_noise_N: [10, 2]}",
         ["randomisation.force_noise_N=[10.0, 2.0]", "low must not exceed high"]),
        (TrainConfig, "policy_kwargs: {net_arch: [64, .nan]}", ["policy_kwargs.net_arch.1", "finite"]),
    ],
)
def test_every_config_model_refuses_infinity_and_inverted_ranges(tmp_path, model, text, words):
    path = tmp_path / "x.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as err:
        load_config(path, model=model)
    for w in words:
        assert w in str(err.value)


def test_error_values_are_bounded():
    with pytest.raises(ConfigError) as err:
        load_config(None, ["gait.task=" + "J" * 10_000])
    assert len(str(err.value)) < 300 and "..." in str(err.value)
    assert MAX_REPR_CHARS < 100


def test_paths_in_a_yaml_resolve_against_its_directory(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    pct = np.linspace(0, 100, 11)
    (data / "ref.csv").write_text("gait_pct,angle_deg\n" + "\n".join(f"{p},{p / 10}" for p in pct))
    sub = tmp_path / "cfg"
    sub.mkdir()
    (sub / "mine.yaml").write_text("gait: {reference_csv: ../data/ref.csv}\n")
    cfg = load_config(sub / "mine.yaml")
    assert cfg.gait.reference_csv == sub.resolve() / "../data/ref.csv"
    assert cfg.gait.reference_csv.is_file()
    # --set paths are the user's, relative to the working directory: made absolute
    cfg = load_config(sub / "mine.yaml", ["gait.torque_csv=t.csv"])
    assert cfg.gait.torque_csv.is_absolute() and cfg.gait.torque_csv.name == "t.csv"


def test_shipped_configs_are_found_by_name_or_path(tmp_path):
    from configs import CONFIG_DIR, find_config

    by_path, by_name = load_config("configs/paper.yaml"), load_config("paper")
    assert by_path == by_name == load_config(PAPER_YAML)
    assert find_config("ppo") == CONFIG_DIR / "train" / "ppo.yaml" == (ROOT / "configs/train/ppo.yaml")
    with pytest.raises(ConfigError, match="file not found.*paper.*train/demo"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="--config demo: file not found"):  # sweeps/demo and train/demo
        find_config("demo")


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


def test_user_torque_and_reference_csvs(tmp_path):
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
        ("gait_pct,torque_Nm_per_kg\n0,1\n50,2,,3\n100,2\n", [":3:", "4 cells, header has 2", "'3'"]),
    ],
)
def test_malformed_csv_names_file_line_and_problem(tmp_path, text, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(CsvFormatError) as err:
        GaitModel(GaitConfig(torque_csv=path))
    assert str(path) in str(err.value)
    for w in words:
        assert w in str(err.value)


def test_a_csv_that_is_not_utf8_names_the_file_and_line(tmp_path):
    path = tmp_path / "latin1.csv"
    path.write_bytes("time_s,force_N\n0,1\n1,2 \u00b0\n".encode("latin-1"))
    with pytest.raises(CsvFormatError, match=r"latin1.csv:3: byte 0xb0 is not UTF-8; the file must be UTF-8"):
        read_numeric_csv(path, ["time_s", "force_N"])
    from envs.gait import load_user_curve
    from envs.gait_dataset import _header

    curve = tmp_path / "torque.csv"
    curve.write_bytes("gait_pct,torque_Nm\n0,1\n100,2 \u00b0\n".encode("latin-1"))
    with pytest.raises(CsvFormatError, match=r"torque.csv:3: byte 0xb0 is not UTF-8"):
        load_user_curve(curve, "torque_Nm")  # a user's reference or torque curve
    curve.write_bytes("gait_pct,\u00b0\n".encode("latin-1"))
    with pytest.raises(CsvFormatError, match=r"torque.csv:1: byte 0xb0 is not UTF-8"):
        _header(curve)  # a dataset's condition file
