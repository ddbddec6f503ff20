"""The gait dataset format, the shipped Bovi 2011 dataset, derived forces and the importer."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from agents.project_config import load_config
from ankle.cli import main
from configs.schema import ConfigError
from envs.env_config import DynamicsConfig, GaitConfig
from envs.gait import GaitModel
from envs.gait_dataset import BOVI_DIR, GRAVITY_M_S2, PCT_GRID, load_dataset
from envs.simulator import AnkleBatch
from sensing.tables import CsvFormatError
from tests.conftest import ROOT


def write_dataset(folder, with_grf=True, stance_pct=55.0, stride_time_s=0.9, mass_kg=80.0):
    """One condition "A": a half-sine moment in N m over stance, a force in N if asked."""
    folder.mkdir()
    stance = stance_pct > PCT_GRID
    moment = np.where(stance, 100.0 * np.sin(np.pi * PCT_GRID / stance_pct), 0.0)
    angle = 10.0 * np.sin(2 * np.pi * PCT_GRID / 100.0) - 5.0
    columns = {"gait_pct": PCT_GRID, "ankle_angle_deg": angle, "ankle_moment_Nm": moment}
    if with_grf:
        columns["grf_vertical_N"] = np.where(stance, 900.0 * np.sin(np.pi * PCT_GRID / stance_pct), 0.0)
    lines = [",".join(columns)] + [",".join(f"{c[k]:.6f}" for c in columns.values()) for k in range(101)]
    (folder / "A.csv").write_text("\n".join(lines) + "\n")
    meta = {
        "name": "test",
        "source": "made up in the test",
        "licence": "CC0",
        "body_mass_kg": mass_kg,
        "conditions": {"A": {"file": "A.csv", "stride_time_s": stride_time_s, "stance_pct": stance_pct}},
    }
    (folder / "dataset.yaml").write_text(yaml.safe_dump(meta))
    return moment, angle


def test_bovi_ships_in_the_format_each_speed_class_a_condition():
    data = load_dataset(BOVI_DIR)
    assert data.conditions == ["Natural", "XS", "S", "M", "L", "Toe", "Heel", "Ascending", "Descending"]
    assert data.meta.speed_conditions == ["XS", "S", "M", "L"] and not data.derived_forces
    natural = data.curves["Natural"]
    assert natural.moment_Nm_per_kg.max() == pytest.approx(1.32, abs=0.02)  # data README: 1.32 at 46 %
    assert int(np.argmax(natural.moment_Nm_per_kg)) in range(44, 49)
    speeds = [data.curves[c].walking_speed_m_s for c in ("XS", "S", "M", "L")]
    assert speeds == sorted(speeds) and speeds[0] == pytest.approx(0.84, abs=0.01)


def test_every_input_of_a_stride_comes_from_the_dataset(tmp_path):
    moment, angle = write_dataset(tmp_path / "ds")
    cfg = GaitConfig(dataset=tmp_path / "ds", task="A", body_mass_kg=60.0)
    stride = GaitModel(cfg).sample_stride(np.random.default_rng(0))
    assert stride.duration_s == 0.9 and stride.stance_pct == 55.0
    assert np.allclose(stride.tau_ext_Nm, moment / 80.0 * 60.0)  # N m per kg of the dataset's subject
    assert np.allclose(stride.theta_ref_deg, angle - angle[0])
    expected_fz = np.where(PCT_GRID < 55, 900.0 * np.sin(np.pi * PCT_GRID / 55.0), 0.0) / 80.0 * 60.0
    assert np.allclose(stride.force_vertical_N, expected_fz, atol=1e-3)
    assert np.allclose(stride.force_rear_N + stride.force_fore_N, stride.force_vertical_N)
    # the simulator: stride time in steps, forces (so the heel strikes) on the dataset's timing
    batch = AnkleBatch(DynamicsConfig(gait=cfg), n_envs=1)
    batch.reset(seeds=[0])
    assert batch.steps_in_stride[0] == 90 and batch.current_stance_pct[0] == 55.0
    total = batch.force_rear_N[0, :91] + batch.force_fore_N[0, :91]
    loaded = np.flatnonzero(total > 50.0)
    assert loaded[0] <= 2 and 0.50 < loaded[-1] / 90 < 0.56


def test_forces_are_derived_from_the_moment_and_stance_when_missing(tmp_path):
    moment, _ = write_dataset(tmp_path / "ds", with_grf=False, stance_pct=58.0)
    data = load_dataset(tmp_path / "ds")
    assert data.derived_forces == ("A",)
    curves = data.curves["A"]
    assert np.all(curves.grf_vertical_bw[PCT_GRID >= 58] == 0.0)
    assert curves.grf_vertical_bw[PCT_GRID < 58].max() == pytest.approx(1.15, abs=0.05)  # level walking
    # moment balance about the ankle where the CoP is not clipped: M = Fz g (x_cop - x_ankle) L
    cop = curves.cop_fraction
    ok = ~np.isnan(cop) & (cop > 0.0) & (cop < 1.0)
    assert ok.sum() > 30
    rebuilt = curves.grf_vertical_bw * GRAVITY_M_S2 * (cop - 0.22) * 0.26
    assert np.allclose(rebuilt[ok], (moment / 80.0)[ok])
    # forefoot takes the load as the moment peaks (late stance), the heel at first contact
    model = GaitModel(GaitConfig(dataset=tmp_path / "ds", task="A"))
    stride = model.sample_stride(np.random.default_rng(0))
    assert stride.force_rear_N[3] > stride.force_fore_N[3]
    assert stride.force_fore_N[40] > stride.force_rear_N[40]


def test_unknown_condition_and_bad_metadata_are_one_line(tmp_path):
    write_dataset(tmp_path / "ds")
    with pytest.raises(
        ConfigError, match=r"gait.task='Natural': not a condition of gait dataset test; valid: A"
    ):
        load_config(None, [f"gait.dataset={tmp_path / 'ds'}"])
    (tmp_path / "ds" / "dataset.yaml").write_text("name: x\nsource: y\nlicence: z\nbody_mass_kg: .inf\n")
    with pytest.raises(ConfigError, match="body_mass_kg=inf"):
        load_dataset(tmp_path / "ds")
    with pytest.raises(ConfigError, match="no dataset.yaml"):
        load_config(None, [f"gait.dataset={tmp_path}"])


def test_torque_csv_in_the_other_unit_names_the_setting(tmp_path):
    (tmp_path / "tau.csv").write_text("gait_pct,torque_Nm\n0,0\n100,0\n")
    with pytest.raises(CsvFormatError, match="--set gait.torque_unit=Nm\\)"):
        GaitModel(GaitConfig(torque_csv=tmp_path / "tau.csv"))
    (tmp_path / "tau.csv").write_text("gait_pct,torque_Nm_per_kg\n0,0\n100,0\n")
    with pytest.raises(CsvFormatError, match="--set gait.torque_unit=Nm_per_kg"):
        GaitModel(GaitConfig(torque_csv=tmp_path / "tau.csv", torque_unit="Nm"))
    (tmp_path / "tau.csv").write_text("gait_pct,torque\n0,0\n100,0\n")
    with pytest.raises(CsvFormatError) as err:
        GaitModel(GaitConfig(torque_csv=tmp_path / "tau.csv"))
    assert "torque_unit" not in str(err.value)  # no hint when neither unit's column is there


def quantity_csv(path, columns, rows=101, unit_row=None, fn=lambda j, p: math.sin(p / 20 + j)):
    lines = ["gait_pct," + ",".join(columns)]
    if unit_row:
        lines.append("unit," + ",".join(unit_row))
    lines += [f"{p}," + ",".join(f"{fn(j, p):.5f}" for j in range(len(columns))) for p in range(rows)]
    path.write_text("\n".join(lines) + "\n")


def importer_inputs(tmp_path):
    quantity_csv(
        tmp_path / "angle.csv", ["S1", "S2"], unit_row=["rad", "rad"], fn=lambda j, p: 0.1 * j + p / 1000
    )
    quantity_csv(
        tmp_path / "moment.csv", ["S1", "S2"], fn=lambda j, p: math.sin(math.pi * p / 60) if p < 60 else 0
    )
    (tmp_path / "meta.csv").write_text(
        "condition,body_mass_kg,stride_time_s,stance_fraction,walking_speed_m_s\nS1,70,1.1,0.61,1.2\nS2,90,1.0,0.6,1.4\n"
    )
    base = [
        "gait",
        "import",
        "--angle",
        str(tmp_path / "angle.csv"),
        "--moment",
        str(tmp_path / "moment.csv"),
        "--meta",
        str(tmp_path / "meta.csv"),
        "--name",
        "two",
        "--source",
        "test",
        "--licence",
        "CC0",
    ]
    return base


def test_importer_writes_a_dataset_the_simulator_walks(tmp_path, capsys):
    base = importer_inputs(tmp_path)
    assert main([*base, "--out", str(tmp_path / "two")]) == 0
    data = load_dataset(tmp_path / "two")
    assert data.conditions == ["S1", "S2"] and data.derived_forces == ("S1", "S2")
    assert data.meta.conditions["S2"].stance_pct == pytest.approx(60.0)
    s2 = data.curves["S2"]
    assert s2.angle_deg[50] == pytest.approx(math.degrees(0.1 + 0.05), rel=1e-4)  # rad -> deg
    cfg = load_config(None, [f"gait.dataset={tmp_path / 'two'}", "gait.task=S2"])
    batch = AnkleBatch(cfg, n_envs=1)
    batch.reset(seeds=[0])
    assert batch.steps_in_stride[0] == 100
    assert main([*base, "--out", str(tmp_path / "two")]) == 2  # exists: refused
    assert "not empty" in capsys.readouterr().err


def test_an_unknown_unit_option_is_named(tmp_path, capsys):
    base = importer_inputs(tmp_path)
    assert main([*base, "--moment-unit", "lbf_ft", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "--moment-unit 'lbf_ft'" in err and "moment.csv" in err and "Nm_per_kg, Nm" in err


def rename(folder, old, new):
    """Subject `old` called `new` in the angle, moment and meta CSVs."""
    for f in ("angle.csv", "moment.csv", "meta.csv"):
        (folder / f).write_text((folder / f).read_text().replace(old, new))


def edit_line(path, line, edit):
    lines = path.read_text().splitlines()
    lines[line - 1] = edit(lines[line - 1])
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "breakage, words",
    [
        (lambda d: quantity_csv(d / "moment.csv", ["S1"]), ["moment.csv:1", "missing column S2"]),
        (
            lambda d: quantity_csv(d / "moment.csv", ["S1", "S2"], rows=100),
            ["moment.csv", "100 data rows", "101"],
        ),
        (
            lambda d: quantity_csv(
                d / "moment.csv", ["S1", "S2"], fn=lambda j, p: math.nan if (j, p) == (1, 30) else 0
            ),
            ["moment.csv:32", "column S2", "NaN"],
        ),
        (
            lambda d: (d / "moment.csv").write_text(
                (d / "moment.csv").read_text().replace("\n41,", "\n39.5,")
            ),
            ["moment.csv:43", "column gait_pct", "increase"],
        ),
        (
            lambda d: quantity_csv(d / "angle.csv", ["S1", "S2"], unit_row=["deg", "grad"]),
            ["angle.csv:2", "column S2", "unknown unit 'grad'", "deg, rad"],
        ),
        (
            lambda d: (d / "meta.csv").write_text("condition,body_mass_kg,stride_time_s\nS1,70,1\n"),
            ["meta.csv:1", "stance_pct or stance_fraction"],
        ),
        (
            lambda d: (d / "meta.csv").write_text(
                "condition,body_mass_kg,stride_time_s,stance_pct\nS1,70,1,60\n"
            ),
            ["meta.csv", "column condition", "S2"],
        ),
        (
            lambda d: quantity_csv(d / "moment.csv", ["S1", "S2", "S3", "S4"]),
            ["moment.csv:1", "column(s) S3, S4 not in", "angle.csv", "(S1, S2)"],
        ),
        (
            lambda d: (d / "meta.csv").write_text((d / "meta.csv").read_text() + "S3,80,1.0,0.6,1.3\n"),
            ["meta.csv:4", "column condition: 'S3' is not a column of", "angle.csv (columns: S1, S2)"],
        ),
        (
            lambda d: (d / "meta.csv").write_text(
                (d / "meta.csv").read_text() + "S3,80,1.0,0.6,1.3\nS4,80,1.0,0.6,1.3\n"
            ),
            ["meta.csv:4", "'S3' is not a column", "also 'S4' on line 5"],
        ),
        (
            lambda d: (d / "meta.csv").write_text(
                "condition,body_mass_kg,stride_time_s,stance_pct,stance_fraction\nS1,70,1,60,\nS2,80,1,61,0.61\n"
            ),
            ["meta.csv:3", "columns stance_pct and stance_fraction: both given ('61' and '0.61')", "one of"],
        ),
        (
            lambda d: (rename(d, "S1", "S 1"), rename(d, "S2", "S_1")),
            ["angle.csv:1", "'S 1' and 'S_1'", "both be written to S_1.csv"],
        ),
        (lambda d: rename(d, "S2", "s1"), ["angle.csv:1", "'S1' and 's1'", "S1.csv and s1.csv"]),
        (
            lambda d: quantity_csv(d / "moment.csv", ["S1", "S2", "S2"]),
            ["moment.csv:1", "column 'S2' is both column 3 and column 4"],
        ),
        (
            lambda d: rename(d, "walking_speed_m_s", "body_mass_kg"),
            ["meta.csv:1", "column 'body_mass_kg' is both column 2 and column 5"],
        ),
        (
            lambda d: (d / "meta.csv").write_text((d / "meta.csv").read_text() + "S1,75,1.0,0.6,1.3\n"),
            ["meta.csv:4", "column condition: 'S1' again (first on line 2)"],
        ),
        (
            lambda d: edit_line(d / "moment.csv", 43, lambda s: s + ",7"),
            ["moment.csv:43", "4 cells, header has 3", "'7'"],
        ),
        (
            lambda d: edit_line(d / "meta.csv", 3, lambda s: s + ",1.5"),
            ["meta.csv:3", "6 cells, header has 5", "'1.5'"],
        ),
        (
            lambda d: rename(d, "S2,90,", "S2,900,"),
            ["meta.csv:3", "column body_mass_kg: '900'", "less than or equal to 250"],
        ),
        (
            lambda d: rename(d, "1.1,0.61", "1.1,0.061"),
            ["meta.csv:2", "column stance_fraction: '0.061' = stance_pct 6.1", "greater than 20"],
        ),
        (
            lambda d: (d / "meta.csv").write_bytes((d / "meta.csv").read_bytes().replace(b"S2", b"S\xb2")),
            ["meta.csv:3", "byte 0xb2 is not UTF-8", "must be UTF-8 text"],
        ),
        (
            lambda d: (d / "angle.csv").write_bytes(
                (d / "angle.csv").read_bytes().replace(b",rad", b",\xb5rad", 1)  # latin-1 micro sign
            ),
            ["angle.csv:2", "byte 0xb5 is not UTF-8"],
        ),
    ],
)
def test_importer_errors_name_file_column_and_row(tmp_path, capsys, breakage, words):
    base = importer_inputs(tmp_path)
    breakage(tmp_path)
    assert main([*base, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    assert "dataset.yaml" not in err  # the user's files are named, not what the import writes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["angle.csv", "meta.csv", "moment.csv"]


@pytest.mark.parametrize("quantity", ["grf", "cop"])
def test_a_force_or_cop_column_not_in_the_angle_csv_is_refused(tmp_path, capsys, quantity):
    base = importer_inputs(tmp_path)
    quantity_csv(tmp_path / f"{quantity}.csv", ["S1", "S2", "S9"], fn=lambda j, p: 0.5)
    given = [f"--{quantity}", str(tmp_path / f"{quantity}.csv")]
    assert main([*base, *given, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"{quantity}.csv:1: column(s) S9 not in" in err and "angle.csv" in err, err
    assert not (tmp_path / "out").exists()


def test_stance_pct_and_stance_fraction_columns_may_share_a_file_one_per_row(tmp_path):
    base = importer_inputs(tmp_path)
    (tmp_path / "meta.csv").write_text(
        "condition,body_mass_kg,stride_time_s,stance_pct,stance_fraction\nS1,70,1.1,61,\nS2,90,1.0,,0.6\n"
    )
    assert main([*base, "--out", str(tmp_path / "two")]) == 0
    conditions = load_dataset(tmp_path / "two").meta.conditions
    assert conditions["S1"].stance_pct == 61.0 and conditions["S2"].stance_pct == pytest.approx(60.0)


def test_a_failed_import_leaves_neither_out_nor_its_temporary_folder(tmp_path, capsys, monkeypatch):
    import envs.gait_import

    def fail(folder):
        assert (folder / "S1.csv").is_file()  # fails while the output is half written
        raise OSError("disk full")

    monkeypatch.setattr(envs.gait_import, "read_meta", fail)
    base = importer_inputs(tmp_path)
    assert main([*base, "--out", str(tmp_path / "runs" / "out")]) == 2
    assert "disk full" in capsys.readouterr().err
    assert list((tmp_path / "runs").iterdir()) == []


def test_trailing_empty_cells_and_a_byte_order_mark_are_accepted(tmp_path):
    """Spreadsheets write both; an empty cell past the header holds no data, so it is accepted."""
    base = importer_inputs(tmp_path)
    edit_line(tmp_path / "moment.csv", 43, lambda s: s + ",,")
    (tmp_path / "meta.csv").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "meta.csv").read_bytes())
    edit_line(tmp_path / "meta.csv", 2, lambda s: s + ", ")
    assert main([*base, "--out", str(tmp_path / "two")]) == 0
    assert load_dataset(tmp_path / "two").meta.conditions["S1"].body_mass_kg == 70.0


def two_condition_scenario(tmp_path):
    """A dataset of conditions A (0.9 s strides) and B (1.3 s), and a scenario set over both,
    the dataset path written relative to the set's YAML."""
    write_dataset(tmp_path / "ds")
    meta = yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())
    meta["conditions"]["B"] = {"file": "A.csv", "stride_time_s": 1.3, "stance_pct": 62.0}
    (tmp_path / "ds" / "dataset.yaml").write_text(yaml.safe_dump(meta))
    sets = tmp_path / "sets"
    sets.mkdir()
    (sets / "mine.yaml").write_text(
        "description: both conditions\nseeds: {start: 0, count: 6}\nstrides: 1\n"
        "gait: {dataset: ../ds, conditions: [A, B]}\nrandomisation: {body_mass_kg: [60, 90]}\n"
    )
    return sets / "mine.yaml"


@pytest.mark.slow
def test_compare_reports_each_condition_of_a_scenario_set(tmp_path):
    import csv

    scenario = two_condition_scenario(tmp_path)
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "compare",
                "--controllers",
                "feedforward",
                "--scenarios",
                str(scenario),
                "--jobs",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted({r["scenario"] for r in rows}) == ["mine:A", "mine:B"]
    assert sum(r["scenario"] == "mine:A" for r in rows) == 6
    assert "mine:A" in (out / "summary.md").read_text() and "mine:B" in (out / "summary.md").read_text()


def test_the_environment_draws_the_conditions_per_episode(tmp_path):
    import gymnasium as gym

    import envs  # noqa: F401

    env = gym.make("SemiActiveAnkle-v0", scenario=str(two_condition_scenario(tmp_path))).unwrapped
    steps = set()
    for seed in range(12):
        env.reset(seed=seed)
        steps.add(int(env.core.batch.steps_in_stride[0]))
    assert steps == {90, 130}  # A's 0.9 s and B's 1.3 s strides at 100 Hz
    bad = tmp_path / "sets" / "bad.yaml"
    bad.write_text("gait: {dataset: ../ds, conditions: [A, Z]}\n")
    with pytest.raises(ConfigError, match=r"gait.conditions \['Z'\] are not conditions of gait dataset test"):
        gym.make("SemiActiveAnkle-v0", scenario=str(bad))


def test_all_speeds_need_speed_conditions(tmp_path):
    import gymnasium as gym

    import envs  # noqa: F401

    write_dataset(tmp_path / "ds")
    config = {
        "gait": {"dataset": str(tmp_path / "ds"), "task": "A"},
        "env": {"randomisation": {"walking_speed_m_s": "all"}},
    }
    with pytest.raises(ValueError, match="walking_speed_m_s=all: the gait dataset has no speed_conditions"):
        gym.make("SemiActiveAnkle-v0", config=config).reset(seed=0)
    with pytest.raises(
        ValueError, match="gait.walking_speed_m_s=1.2: gait dataset test has no speed_conditions"
    ):
        GaitModel(GaitConfig(dataset=tmp_path / "ds", task="A", walking_speed_m_s=1.2))


def test_a_training_yaml_trains_on_a_scenario_sets_dataset_with_paths_relative_to_it(tmp_path):
    from agents.train_config import load_train_config
    from agents.training import project_config

    scenario = two_condition_scenario(tmp_path)
    (tmp_path / "paper-copy.yaml").write_text((ROOT / "configs" / "paper.yaml").read_text())
    train_dir = tmp_path / "train"
    train_dir.mkdir()
    (train_dir / "t.yaml").write_text(
        "project_config: ../paper-copy.yaml\ntraining_scenario: ../sets/mine.yaml\n"
        "eval: {scenario: ../sets/mine.yaml}\ntotal_timesteps: 1000\n"
    )
    tcfg = load_train_config(train_dir / "t.yaml")
    assert tcfg.project_config == train_dir.resolve() / "../paper-copy.yaml"
    assert tcfg.eval.scenario == str(train_dir.resolve() / "../sets/mine.yaml")
    cfg = project_config(tcfg)
    assert cfg.gait.dataset.resolve() == (scenario.parent / "../ds").resolve() == (tmp_path / "ds").resolve()
    assert cfg.env.randomisation.conditions == ["A", "B"] and cfg.gait.task == "A"


def test_the_readmes_worked_import_example_imports_and_walks(tmp_path, capsys):
    """README's `ankle gait import` example (docs/examples/gait-import/) runs as written: its
    subjects import, S02 (Bovi's Natural curves) carries those curves and walks at the paper's
    2.47 deg under the feedforward schedule, and its scenario set points at the import's --out."""
    example = ROOT / "docs" / "examples" / "gait-import"
    out = tmp_path / "my-lab"
    args = ["gait", "import", "--angle", str(example / "angle.csv"), "--moment", str(example / "moment.csv"),
            "--meta", str(example / "subjects.csv"), "--name", "my-lab", "--source", "s", "--licence", "l",
            "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "3 conditions (S01, S02, S03); plantar forces derived from the moment for 3 of them" in printed
    dataset = load_dataset(out)
    natural = load_dataset(BOVI_DIR)
    assert np.allclose(dataset.curves["S02"].angle_deg, natural.curves["Natural"].angle_deg, atol=1e-5)
    sim = tmp_path / "s02"
    walk = ["--set", f"gait.dataset={out}", "--set", "gait.task=S02", "--set", "gait.body_mass_kg=75"]
    assert main(["simulate", *walk, "--out", str(sim)]) == 0
    rmse_deg = json.loads((sim / "summary.json").read_text())["mean"]["rmse_10_55_deg"]
    assert rmse_deg == pytest.approx(2.47, abs=0.01)
    scenario = yaml.safe_load((example / "my_subjects.yaml").read_text())
    assert (example / scenario["gait"]["dataset"]).resolve() == (ROOT / "runs" / "gait" / "my-lab").resolve()


# ---- smaller gaps of issue 29 (item 12) ------------------------------------------------------


@pytest.mark.parametrize("file", ["../elsewhere.csv", "/etc/passwd", "sub/../../x.csv", "C:\\\\x.csv"])
def test_a_dataset_yaml_naming_a_file_outside_its_folder_is_refused(tmp_path, file):
    write_dataset(tmp_path / "ds")
    meta = yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())
    meta["conditions"]["A"]["file"] = file
    (tmp_path / "ds" / "dataset.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(ConfigError, match=r"conditions.A.file=.*inside the dataset folder") as err:
        load_dataset(tmp_path / "ds")
    assert "\n" not in str(err.value)


def test_a_symlink_out_of_the_dataset_folder_is_refused(tmp_path):
    write_dataset(tmp_path / "ds")
    (tmp_path / "ds" / "A.csv").rename(tmp_path / "outside.csv")
    (tmp_path / "ds" / "A.csv").symlink_to(tmp_path / "outside.csv")
    with pytest.raises(ConfigError, match=r"conditions.A.file='A.csv' leads out of the dataset folder"):
        load_dataset(tmp_path / "ds")


def test_a_50_mb_csv_cell_is_refused_naming_the_file_and_line(tmp_path, capsys):
    """5 MB here: past csv's 131,072-character field limit as 50 MB is, at a tenth of the time."""
    write_dataset(tmp_path / "ds")
    csv_path = tmp_path / "ds" / "A.csv"
    lines = csv_path.read_text().splitlines()
    lines[3] = "1" * 5_000_000 + lines[3]
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CsvFormatError, match=rf"{csv_path}:4: not a CSV row \(field larger than field limit"):
        load_dataset(tmp_path / "ds")
    base = importer_inputs(tmp_path)
    angle = tmp_path / "angle.csv"
    rows = angle.read_text().splitlines()
    rows[5] = rows[5] + "x" * 5_000_000
    angle.write_text("\n".join(rows) + "\n")
    assert main([*base, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{angle}:6: not a CSV row" in err


def test_an_import_of_100k_subject_columns_is_refused_at_the_header(tmp_path, capsys):
    base = importer_inputs(tmp_path)
    names = [f"S{k}" for k in range(100_000)]
    quantity_csv(tmp_path / "angle.csv", names, rows=3, fn=lambda j, p: 0.0)
    with (tmp_path / "angle.csv").open("a") as f:
        f.write("not,a,number\n")  # a body line read first would be refused for this instead
    assert main([*base, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "100000 subject or trial columns; at most 2000" in err


def test_an_import_at_the_column_limit_reads_every_subject(tmp_path):
    """2000 subjects (the limit) read whole; past it the header is refused before the body is
    read (the test above), which is what bounds the work, not a timer here."""
    from envs.gait_import import MAX_CONDITIONS, read_meta_csv, read_quantity_csv

    names = [f"S{k}" for k in range(MAX_CONDITIONS)]
    quantity_csv(tmp_path / "angle.csv", names, fn=lambda j, p: 0.1 * j + p / 1000)
    rows = "".join(f"{n},70,1.1,0.6\n" for n in names)
    (tmp_path / "meta.csv").write_text("condition,body_mass_kg,stride_time_s,stance_fraction\n" + rows)
    _, columns = read_quantity_csv(tmp_path / "angle.csv", "angle", "deg")
    table = read_meta_csv(tmp_path / "meta.csv", list(columns))
    assert len(table) == MAX_CONDITIONS and list(table) == names
