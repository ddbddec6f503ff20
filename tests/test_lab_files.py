"""Lab files into gait datasets: OpenSim Storage files and C3D, events, strides, conventions.

The references are the real files themselves, read here with numpy's own text reader
(np.loadtxt) and with ezc3d directly, and the lab's own event marking in the C3D file
(tests/data/*/SOURCE.md says where each file comes from)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from agents.project_config import DEFAULT_PROJECT_YAML, load_config
from agents.scenario_runs import scenario_batch
from ankle.cli import main
from ankle.simulate import simulate
from envs.c3d_trial import load_c3d, plate_contacts, plate_events, section_events
from envs.gait import GaitModel
from envs.gait_conventions import Conventions
from envs.gait_dataset import GRAVITY_M_S2, PCT_GRID, load_dataset
from envs.gait_events import GaitEvents, cut_strides, events_from_force
from envs.lab_import import LabTrial, conditions, trial_strides
from envs.opensim_storage import LabFileError, model_mass_kg, read_storage
from envs.scenario_sets import load_scenario
from envs.simulator import SubjectParameters
from tests.conftest import ROOT

DATA = ROOT / "tests" / "data"
OSIM = DATA / "opensim"
IK, ID = OSIM / "subject01_walk_IK.mot", OSIM / "subject01_walk_ID.sto"
GRF, MODEL = OSIM / "subject01_walk1_grf_vertical.mot", OSIM / "subject01_bodies.osim"
QUALISYS = DATA / "c3d" / "Qualisys.c3d"
MASS_KG = 72.6


def loadtxt(path, header_lines):
    """An independent reading of a Storage file: labels and a numpy array."""
    lines = path.read_text().splitlines()
    return lines[header_lines].split("\t"), np.loadtxt(path, skiprows=header_lines + 1)


def opensim_args(out, *extra, ik=IK, id_=ID, grf=GRF):
    args = ["gait", "import", "--opensim-ik", str(ik), "--opensim-id", str(id_), "--model", str(MODEL)]
    if grf is not None:
        args += ["--grf", str(grf)]
    return [
        *args,
        *extra,
        "--name",
        "subject01",
        "--source",
        "opensim-models",
        "--licence",
        "CC-BY-3.0",
        "--out",
        str(out),
    ]


def trials_args(trials, out):
    """`ankle gait import --trials` of a test dataset named lab."""
    fixed = ["gait", "import", "--name", "lab", "--source", "test", "--licence", "CC0"]
    return [*fixed, "--trials", str(trials), "--out", str(out)]


def crossings(time, force, threshold=20.0):
    """Threshold crossings of a force, written out plainly (the reference for the events)."""
    up, down = [], []
    for k in range(len(force) - 1):
        f0, f1 = force[k], force[k + 1]
        if (f0 < threshold) != (f1 < threshold):
            t = time[k] + (threshold - f0) / (f1 - f0) * (time[k + 1] - time[k])
            (up if f1 >= threshold else down).append(t)
    return up, down


def test_the_storage_reader_reads_opensims_files_as_numpy_does():
    ik = read_storage(IK)
    labels, data = loadtxt(IK, 10)
    assert ik.in_degrees is True and list(ik.columns) == [c.strip() for c in labels]
    assert np.array_equal(ik.columns["ankle_angle_r"], data[:, labels.index("ankle_angle_r")])
    assert ik.time_s[0] == 0.0 and ik.time_s[-1] == 2.5 and ik.time_s.size == 151
    dyn = read_storage(ID)
    assert dyn.in_degrees is False and "ankle_angle_l_moment" in dyn.columns
    assert model_mass_kg(MODEL) == pytest.approx(MASS_KG, abs=1e-9)


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda t: t.replace("endheader", "end"), "no 'endheader' line"),
        (lambda t: t.replace("nRows=151", "nRows=150"), ":3: nRows=150 but the file has 151"),
        (lambda t: t.replace("inDegrees=yes", "inDegrees=maybe"), ":5: inDegrees='maybe'; allowed: yes, no"),
        (lambda t: t.replace("      0.01666667", "      0.0x", 1), "column time: '0.0x' is not a number"),
        (lambda t: t.replace("      0.01666667", "      0.00000000", 1), "time must increase strictly"),
        (lambda t: t.replace("      0.01666667", "      nan", 1), "column time: 'nan' is not finite"),
    ],
)
def test_a_malformed_storage_file_is_one_line_naming_the_line(tmp_path, edit, words):
    bad = tmp_path / "bad.mot"
    bad.write_text(edit(IK.read_text()))
    with pytest.raises(LabFileError, match=None) as err:
        read_storage(bad)
    assert words in str(err.value) and str(bad) in str(err.value) and "\n" not in str(err.value)


def test_a_model_with_entities_is_refused_without_expanding_them(tmp_path):
    bomb = tmp_path / "bomb.osim"
    bomb.write_text(
        '<?xml version="1.0"?><!DOCTYPE m [<!ENTITY a "aaaa">]><OpenSimDocument>&a;</OpenSimDocument>'
    )
    with pytest.raises(LabFileError, match="declares a DOCTYPE or ENTITY"):
        model_mass_kg(bomb)


def test_a_lab_file_that_would_hang_or_is_too_large_is_refused_unread(tmp_path, monkeypatch):
    import os

    import envs.opensim_storage as storage

    fifo = tmp_path / "walk.mot"
    os.mkfifo(fifo)  # opened non-blocking and refused: reading it would wait forever
    with pytest.raises(ValueError, match="walk.mot: not a regular file"):
        read_storage(fifo)
    monkeypatch.setattr(storage, "MAX_MODEL_BYTES", 1000)
    with pytest.raises(ValueError, match=r"bodies.osim: .* more than the .* allowed; refused unread"):
        model_mass_kg(MODEL)


def test_opensims_walk_imports_each_stride_and_its_strides_simulate(tmp_path, capsys):
    out = tmp_path / "walk"
    assert main(opensim_args(out, "--strides", "each")) == 0
    printed = capsys.readouterr().out
    assert "1 stride(s) from subject01_walk1_grf_vertical.mot:ground_force_vy >= 20 N" in printed
    assert "internal plantarflexor moment negative in the file" in printed
    data = load_dataset(out)
    (name,) = data.conditions
    cond = data.meta.conditions[name]
    # events: the right foot's vertical force crossing 20 N, written out plainly above
    labels, grf = loadtxt(GRF, 6)
    up, down = crossings(grf[:, 0], grf[:, labels.index("ground_force_vy")])
    assert up == pytest.approx([0.61818, 1.85222], abs=1e-4) and down[1] == pytest.approx(1.40865, abs=1e-4)
    assert cond.stride_time_s == pytest.approx(up[1] - up[0], abs=1e-4)
    assert cond.stance_pct == pytest.approx(100 * (down[1] - up[0]) / (up[1] - up[0]), abs=0.01)
    assert cond.body_mass_kg == MASS_KG and cond.subject == "S01"
    # curves: numpy's reading, resampled at the 101 points, OpenSim's moment negated, per kg
    ik_labels, ik = loadtxt(IK, 10)
    id_labels, dyn = loadtxt(ID, 6)
    at = up[0] + PCT_GRID / 100 * (up[1] - up[0])
    angle = np.interp(at, ik[:, 0], ik[:, ik_labels.index("ankle_angle_r")])
    moment = -np.interp(
        at, ik[:, 0], np.interp(ik[:, 0], dyn[:, 0], dyn[:, id_labels.index("ankle_angle_r_moment")])
    )
    curves = data.curves[name]
    assert np.allclose(curves.angle_deg, angle, atol=1e-5)
    assert np.allclose(curves.moment_Nm_per_kg, moment / MASS_KG, atol=1e-5)
    assert np.allclose(
        curves.grf_vertical_bw, np.interp(at, grf[:, 0], grf[:, 1]) / (MASS_KG * GRAVITY_M_S2), atol=1e-5
    )
    assert not data.derived_forces  # the measured force, not the template
    assert 1.5 < curves.moment_Nm_per_kg.max() < 2.0 and 45 <= int(np.argmax(curves.moment_Nm_per_kg)) <= 55
    cfg = load_config(DEFAULT_PROJECT_YAML, [f"gait.dataset={out}", f"gait.task={name}"])
    run = simulate(cfg, "feedforward", 1)
    assert run.metrics[0]["rmse_10_55_deg"] < 2.0  # the paper's schedule follows this walk's reference
    assert run.column("time_s")[-1] == pytest.approx(cond.stride_time_s, abs=0.02)


def test_a_trial_shorter_than_a_stride_is_refused_and_counted(tmp_path, capsys):
    """Gait2354's kinematics cover 0.4..1.6 s; the right foot's stride runs 0.618..1.852 s."""
    out = tmp_path / "short"
    args = opensim_args(out, ik=OSIM / "subject01_walk1_ik.mot", id_=OSIM / "inverse_dynamics.sto")
    assert main([*args, "--grf-column", "ground_force_vy"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no complete stride; 1 stride(s) refused (0.618 s: 0.618..1.852 s is not inside" in err
    assert "0.400..1.600 s" in err and "\n" not in err and not out.exists()


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (
            ["--moment-positive", "plantarflexor"],
            "--moment-positive plantarflexor --moment-frame internal: the file "
            "contradicts it: the push-off moment at the stride at 0.618 s is -1.27 N m/kg",
        ),
        (["--angle-positive", "plantarflexion"], "--angle-positive plantarflexion: the file contradicts it"),
        (
            ["--angle-unit", "rad"],
            "subject01_walk_IK.mot says inDegrees=yes",
        ),
        (
            ["--moment-unit", "Nm_per_kg"],
            "--moment-unit Nm_per_kg: the peak moment 130 for 72.6 kg at the stride "
            "at 0.618 s: it looks like Nm",
        ),
        (["--side", "r", "--grf-column", "1_ground_force_vy"], "side r: the ankle moment in swing is"),
        (["--side", "x"], "--side 'x': allowed: r, l"),
        (["--strides", "all"], "--strides 'all': allowed: each, mean"),
        (["--angle-unit", "grad"], "--angle-unit 'grad': allowed: deg, rad"),  # before the file's own
        (["--moment-frame", "inner"], "--moment-frame 'inner': allowed: internal, external"),
    ],
)
def test_a_stated_convention_the_file_contradicts_is_refused_in_one_line(tmp_path, capsys, extra, words):
    assert main(opensim_args(tmp_path / "x", *extra)) == 2
    err = capsys.readouterr().err.strip()
    assert words in err
    assert "\n" not in err and not (tmp_path / "x").exists()


def test_the_stated_conventions_that_hold_pass_and_external_is_internal_negated(tmp_path, capsys):
    assert (
        main(
            opensim_args(
                tmp_path / "a",
                "--moment-positive",
                "dorsiflexor",
                "--angle-positive",
                "dorsiflexion",
                "--moment-unit",
                "Nm",
            )
        )
        == 0
    )
    assert "moment internal, dorsiflexor positive (stated, checked at push-off)" in capsys.readouterr().out
    assert (
        main(opensim_args(tmp_path / "b", "--moment-positive", "plantarflexor", "--moment-frame", "external"))
        == 0
    )
    a, b = load_dataset(tmp_path / "a"), load_dataset(tmp_path / "b")
    assert np.array_equal(
        a.curves[a.conditions[0]].moment_Nm_per_kg, b.curves[b.conditions[0]].moment_Nm_per_kg
    )


def test_a_flipped_angle_is_detected_and_turned_back(tmp_path):
    """The same trial with plantarflexion positive imports to the same curves."""
    flipped = tmp_path / "flipped_IK.mot"
    lines = IK.read_text().splitlines()
    column = lines[10].split("\t").index("ankle_angle_r")
    for k in range(11, len(lines)):
        cells = lines[k].split()
        cells[column] = repr(-float(cells[column]))
        lines[k] = "\t".join(cells)
    flipped.write_text("\n".join(lines) + "\n")
    assert main(opensim_args(tmp_path / "a")) == 0
    assert main(opensim_args(tmp_path / "b", ik=flipped)) == 0
    a, b = load_dataset(tmp_path / "a"), load_dataset(tmp_path / "b")
    assert np.allclose(a.curves[a.conditions[0]].angle_deg, b.curves[b.conditions[0]].angle_deg, atol=1e-9)


def test_events_from_a_list_or_a_file_and_out_of_order_ones_are_refused_and_counted(tmp_path, capsys):
    out = tmp_path / "listed"
    assert main(opensim_args(out, "--foot-strikes", "0.6182,1.8522", "--foot-offs", "1.4086", grf=None)) == 0
    cond = load_dataset(out).meta.conditions
    assert next(iter(cond.values())).stride_time_s == pytest.approx(1.234, abs=1e-4)
    events = tmp_path / "events.csv"
    events.write_text(
        "time_s,event,side\n0.6182,Foot Strike,right\n1.2452,foot_strike,l\n1.4086,TO,r\n1.8522,HS,R\n"
    )
    assert main(opensim_args(tmp_path / "file", "--events", str(events), grf=None)) == 0
    capsys.readouterr()
    # two strikes with no foot off between them, then a stride with two foot offs: both refused, counted
    cut = cut_strides(
        GaitEvents(np.array([0.2, 0.6182, 1.8522, 2.4]), np.array([1.4086, 2.0, 2.1]), "test"),
        read_storage(IK).time_s,
        {"angle": read_storage(IK).columns["ankle_angle_r"]},
    )
    assert len(cut.strides) == 1 and len(cut.refused) == 2
    assert "2 foot offs between the foot strikes at 1.852 and 2.400 s" in cut.refusal_summary()
    assert "0.200 s: no foot off between the foot strikes at 0.200 and 0.618 s" in cut.refusal_summary()
    # a stance the format cannot hold (20..95 %) is refused, not clipped
    late = cut_strides(
        GaitEvents(np.array([0.6182, 1.8522]), np.array([1.82]), "test"),
        read_storage(IK).time_s,
        {"angle": read_storage(IK).columns["ankle_angle_r"]},
    )
    assert not late.strides and late.refused == [(0.6182, "stance_pct 97.4: Input should be less than 95")]
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,event\n0.6,Foot Strike\n0.9,landing\n")
    assert main(opensim_args(tmp_path / "bad", "--events", str(bad), grf=None)) == 2
    assert f"{bad}:3: column event: 'landing'; allowed: foot_strike, foot_off" in capsys.readouterr().err
    extra = tmp_path / "extra.csv"  # a value past the header belongs to no column: refused, not dropped
    extra.write_text("time_s,event\n0.6182,Foot Strike,r\n")
    assert main(opensim_args(tmp_path / "extra", "--events", str(extra), grf=None)) == 2
    assert f"{extra}:2: 3 cells, header has 2; cell 3 ('r') is past the last" in capsys.readouterr().err
    latin = tmp_path / "latin.csv"
    latin.write_bytes("time_s,event\n0.6182,Fu\xdfkontakt\n".encode("latin-1"))
    assert main(opensim_args(tmp_path / "latin", "--events", str(latin), grf=None)) == 2
    assert str(latin) in capsys.readouterr().err  # the file is named, not only the codec's complaint


def test_given_events_and_two_vertical_forces_take_this_foots_force(tmp_path):
    # the left foot's events from a list; its force is the column its moment fits, not the first
    labels, grf = loadtxt(GRF, 6)
    up, down = crossings(grf[:, 0], grf[:, labels.index("1_ground_force_vy")])
    strikes, offs = ",".join(f"{t:.4f}" for t in up), ",".join(f"{t:.4f}" for t in down)
    out = tmp_path / "left"
    assert main(opensim_args(out, "--side", "l", "--foot-strikes", strikes, "--foot-offs", offs)) == 0
    data = load_dataset(out)
    cond = data.meta.conditions[data.conditions[0]]
    at = up[0] + PCT_GRID / 100 * cond.stride_time_s
    left = np.interp(at, grf[:, 0], grf[:, labels.index("1_ground_force_vy")]) / (MASS_KG * GRAVITY_M_S2)
    assert np.allclose(data.curves[data.conditions[0]].grf_vertical_bw, left, atol=1e-3)


def synthetic_trial(n_strides=3, spread=0.05):
    """Strides of a half-sine moment and a push-off angle, each 1.1 s (+- spread) long."""
    rng = np.random.default_rng(0)
    durations = 1.1 + spread * rng.standard_normal(n_strides)
    strikes = np.concatenate([[0.0], np.cumsum(durations)])
    t = np.arange(0.0, strikes[-1] + 0.1, 0.01)
    phase = np.interp(t, strikes, np.arange(strikes.size), right=np.nan) % 1.0
    phase[np.isnan(phase)] = (t[np.isnan(phase)] - strikes[-1]) / durations[-1]
    stance = phase < 0.62
    moment = np.where(stance, -100.0 * np.sin(np.pi * phase / 0.62) ** 2, 0.0)  # OpenSim's sign
    angle = np.where(stance, 10 * np.sin(np.pi * phase / 0.62) - 20 * np.clip(phase - 0.45, 0, None), -5.0)
    offs = strikes[:-1] + 0.62 * durations
    events = GaitEvents(strikes, offs, "synthetic")
    return LabTrial(
        "synthetic", "r", t, angle, moment, events, 70.0, Conventions(angle_unit="deg")
    ), durations


def test_mean_and_sd_of_the_strides_and_their_timing():
    trial, durations = synthetic_trial()
    result = trial_strides(trial)
    assert len(result.strides) == 3 and not result.cut.refused
    tables, entries = conditions(result, "mean")
    (name,) = tables
    assert name == "S01_trial1_r"
    stack = np.stack([s.curves["ankle_moment_Nm_per_kg"] for s in result.strides])
    assert np.allclose(tables[name]["ankle_moment_Nm_per_kg"], stack.mean(axis=0))
    assert np.allclose(tables[name]["ankle_moment_Nm_per_kg_sd"], stack.std(axis=0, ddof=1))
    assert tables[name]["ankle_moment_Nm_per_kg"].max() == pytest.approx(100 / 70, rel=1e-3)
    assert entries[name]["stride_time_s"] == pytest.approx(durations.mean(), abs=1e-4)
    assert entries[name]["stride_time_sd_s"] == pytest.approx(durations.std(ddof=1), abs=1e-4)
    assert entries[name]["stance_pct"] == pytest.approx(62.0, abs=0.01)
    each, _ = conditions(result, "each")
    assert list(each) == ["S01_trial1_r_stride1", "S01_trial1_r_stride2", "S01_trial1_r_stride3"]


def test_a_stride_with_invalid_samples_is_refused_and_counted():
    trial, _ = synthetic_trial()
    angle = trial.angle.copy()
    angle[150] = np.nan  # in the second stride
    result = trial_strides(LabTrial(**{**trial.__dict__, "angle": angle}))
    assert len(result.strides) == 2 and len(result.cut.refused) == 1
    assert "angle has invalid (NaN) samples" in result.cut.refused[0][1]


def write_pig_c3d(path, moment_sign=1.0, events=True):
    """A C3D in Plug-in Gait's layout (RAnkleAngles / RAnkleMoment X, deg and N mm/kg, internal
    plantarflexor positive) holding the OpenSim example's curves, and Foot Strike / Foot Off
    events at the force's crossings."""
    ezc3d = pytest.importorskip("ezc3d")
    ik, dyn, grf = read_storage(IK), read_storage(ID), read_storage(GRF)
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [60]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ("Subject:RAnkleAngles", "Subject:RAnkleMoment")
    points = np.zeros((4, 2, ik.time_s.size))
    points[0, 0] = ik.columns["ankle_angle_r"]
    points[0, 1] = -moment_sign * dyn.columns["ankle_angle_r_moment"] / MASS_KG * 1000.0
    points[3] = 1.0
    c3d["data"]["points"] = points
    c3d.add_parameter("POINT", "ANGLE_UNITS", ["deg"])
    c3d.add_parameter("POINT", "MOMENT_UNITS", ["Nmm"])
    if events:
        ev = events_from_force(grf.time_s, grf.columns["ground_force_vy"], "right")
        for t in ev.foot_strikes_s:
            c3d.add_event([0, float(t)], context="Right", label="Foot Strike")
        for t in ev.foot_offs_s:
            c3d.add_event([0, float(t)], context="Right", label="Foot Off")
    c3d.write(str(path))
    return path


def c3d_args(path, out, *extra):
    return [
        "gait",
        "import",
        "--c3d",
        str(path),
        "--body-mass-kg",
        str(MASS_KG),
        *extra,
        "--name",
        "pig",
        "--source",
        "test",
        "--licence",
        "CC0",
        "--out",
        str(out),
    ]


def test_a_plug_in_gait_c3d_imports_to_the_same_curves_as_the_opensim_files(tmp_path, capsys):
    pig = write_pig_c3d(tmp_path / "pig.c3d")
    assert main(c3d_args(pig, tmp_path / "from_c3d")) == 0
    printed = capsys.readouterr().out
    assert "pig.c3d's EVENT section" in printed and "moment unit Nmm_per_kg (detected)" in printed
    assert main(c3d_args(pig, tmp_path / "rad", "--angle-unit", "rad")) == 2  # the file says deg
    assert f"--angle-unit rad: {pig} says POINT:ANGLE_UNITS=deg" in capsys.readouterr().err
    assert main(opensim_args(tmp_path / "from_opensim")) == 0
    a, b = load_dataset(tmp_path / "from_c3d"), load_dataset(tmp_path / "from_opensim")
    ca, cb = a.curves[a.conditions[0]], b.curves[b.conditions[0]]
    assert np.allclose(ca.angle_deg, cb.angle_deg, atol=1e-3)  # float32 in the C3D
    assert np.allclose(ca.moment_Nm_per_kg, cb.moment_Nm_per_kg, atol=1e-5)
    assert ca.stride_time_s == pytest.approx(cb.stride_time_s, abs=1e-5)
    cfg = load_config(
        DEFAULT_PROJECT_YAML, [f"gait.dataset={tmp_path / 'from_c3d'}", f"gait.task={a.conditions[0]}"]
    )
    assert simulate(cfg, "feedforward", 1).metrics[0]["rmse_10_55_deg"] < 5.0


def test_a_c3d_whose_moment_is_external_is_refused_when_stated_internal(tmp_path, capsys):
    pig = write_pig_c3d(tmp_path / "ext.c3d", moment_sign=-1.0)
    assert (
        main(
            c3d_args(pig, tmp_path / "x", "--moment-positive", "plantarflexor", "--moment-frame", "internal")
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "the file contradicts it" in err and "internal plantarflexor moment is negative" in err
    assert "\n" not in err


def test_qualisys_c3d_plates_find_the_events_the_lab_marked():
    """A real C3D: each force plate's contact starts at the lab's foot strike (within 10 ms) and
    ends at its foot off (within 25 ms: the 20 N threshold is crossed before the toe leaves)."""
    pytest.importorskip("ezc3d")
    c3d = load_c3d(QUALISYS, force_plates=True)
    right, left = section_events(c3d, QUALISYS, "r"), section_events(c3d, QUALISYS, "l")
    assert right.foot_strikes_s == pytest.approx([4.05, 5.03], abs=1e-6)
    assert right.foot_offs_s == pytest.approx([3.685, 4.65], abs=1e-6)
    assert left.foot_strikes_s == pytest.approx([3.59, 4.535], abs=1e-6)
    contacts = plate_contacts(c3d, QUALISYS)
    assert [plate for plate, _, _ in contacts] == [0, 1]
    (_, l_strike, l_off), (_, r_strike, r_off) = contacts
    assert abs(l_strike - 3.59) < 0.01 and abs(r_strike - 4.05) < 0.01
    assert abs(l_off - 4.16) < 0.025 and abs(r_off - 4.65) < 0.025
    # a plate's contact is the foot's whose moment is loaded during it: a left ankle moment over
    # the lab's left stance claims plate 0's contact, not plate 1's (the right foot's)
    t = np.linspace(3.52, 5.215, 340)
    moment = np.where((t > 3.59) & (t < 4.16), 90.0, 1.0)
    claimed = plate_events(c3d, QUALISYS, t, moment, 20.0)
    assert claimed.foot_strikes_s == pytest.approx([l_strike]) and claimed.foot_offs_s == pytest.approx(
        [l_off]
    )
    # the left stride from the lab's events: stride time and stance fraction
    cut = cut_strides(left, t, {"x": np.zeros(340)})
    (stride,) = cut.strides
    assert stride.duration_s == pytest.approx(0.945, abs=1e-6) and stride.stance_pct == pytest.approx(
        100 * (4.16 - 3.59) / 0.945, abs=1e-3
    )


def test_a_c3d_without_model_outputs_is_one_line(tmp_path, capsys):
    pytest.importorskip("ezc3d")
    assert main(c3d_args(QUALISYS, tmp_path / "x")) == 2
    err = capsys.readouterr().err.strip()
    assert "no point 'RAnkleAngles' (the lab model's output); points include" in err and "\n" not in err


def three_trials_csv(tmp_path):
    """Two subjects' trials: S01's walk (OpenSim, both feet, the model's mass), S02's (a C3D, 81.5 kg)."""
    pig = write_pig_c3d(tmp_path / "pig.c3d")
    trials = tmp_path / "trials.csv"
    rows = [
        "subject,trial,side,ik,id,grf,c3d,model,body_mass_kg",
        f"S01,walk1,r,{IK},{ID},{GRF},,{MODEL},",
        f"S01,walk1,l,{IK},{ID},{GRF},,{MODEL},",
        f"S02,walk7,r,,,,{pig},,81.5",
    ]
    trials.write_text("\n".join(rows) + "\n")
    return trials


def test_many_trials_give_one_condition_per_subject_and_trial_with_its_mass(tmp_path, capsys):
    trials, out = three_trials_csv(tmp_path), tmp_path / "lab"
    assert main([*trials_args(trials, out), "--body-mass-kg", "80", "--side", "l"]) == 2  # one trial's
    err = capsys.readouterr().err
    assert "--trials: --side, --body-mass-kg describe one trial; give them in the trials CSV" in err
    assert main(trials_args(trials, out)) == 0
    meta = load_dataset(out).meta
    assert list(meta.conditions) == ["S01_walk1_r", "S01_walk1_l", "S02_walk7_r"]
    assert [c.subject for c in meta.conditions.values()] == ["S01", "S01", "S02"]
    assert [c.body_mass_kg for c in meta.conditions.values()] == [MASS_KG, MASS_KG, 81.5]


def test_scenario_sets_draw_a_lab_datasets_subjects_at_their_own_mass(tmp_path, capsys):
    out = tmp_path / "lab"
    assert main(trials_args(three_trials_csv(tmp_path), out)) == 0
    capsys.readouterr()
    sets = tmp_path / "sets"
    sets.mkdir()
    (sets / "lab.yaml").write_text(
        yaml.safe_dump({"seeds": {"count": 2}, "strides": 1, "gait": {"dataset": "../lab"}})
    )
    per_subject = load_scenario(sets / "lab.yaml").split("subject")
    assert [s.name for s in per_subject] == ["lab:S01", "lab:S02"]
    assert per_subject[0].randomisation.conditions == ["S01_walk1_r", "S01_walk1_l"]
    # each subject walks at its own mass when the set says so, per subject and per condition
    (sets / "own_mass.yaml").write_text(
        yaml.safe_dump(
            {
                "seeds": {"count": 3},
                "gait": {"dataset": "../lab", "subjects": ["S01", "S02"]},
                "randomisation": {"body_mass_kg": "condition"},
            }
        )
    )
    own = load_scenario(sets / "own_mass.yaml")
    cfg = load_config(DEFAULT_PROJECT_YAML, [])
    s02 = own.split("subject")[1], own.split("condition")[2]  # S02's set, S02_walk7_r's set
    assert [set(scenario_batch(cfg, s).subjects.body_mass_kg.tolist()) for s in s02] == [{81.5}, {81.5}]
    gait = GaitModel(cfg.gait.model_copy(update={"dataset": out}))
    for scenario, mass in (
        (own.split("condition")[0], MASS_KG),
        (per_subject[1], 75.0),
    ):  # 75: the gait section's
        subject = SubjectParameters.draw(
            cfg,
            scenario.randomisation,
            np.random.default_rng(0),
            gait.speed_range_m_s,
            gait.conditions,
            gait.condition_masses_kg,
        )
        assert subject.body_mass_kg.tolist() == [mass]
    # leave S01 out: the set draws S02's conditions only
    (sets / "without_s01.yaml").write_text(
        yaml.safe_dump({"gait": {"dataset": "../lab", "exclude_subjects": ["S01"]}})
    )
    assert load_scenario(sets / "without_s01.yaml").randomisation.conditions == ["S02_walk7_r"]
    (sets / "bad.yaml").write_text(yaml.safe_dump({"gait": {"dataset": "../lab", "subjects": ["S09"]}}))
    assert main(["compare", "--scenarios", str(sets / "bad.yaml"), "--out", str(tmp_path / "c")]) == 2
    assert "subjects ['S09'] are not subjects of gait dataset lab; valid: S01, S02" in capsys.readouterr().err
    bovi = sets / "bovi.yaml"
    bovi.write_text("gait: {conditions: [Natural, XS]}\n")
    assert (
        main(["compare", "--scenarios", str(bovi), "--group-by", "subject", "--out", str(tmp_path / "c")])
        == 2
    )
    assert "condition 'Natural' of gait dataset" in capsys.readouterr().err


@pytest.mark.slow
def test_compare_groups_a_lab_dataset_by_subject(tmp_path):
    import csv

    trials = tmp_path / "trials.csv"
    trials.write_text(
        f"subject,trial,side,ik,id,grf,model\nS01,walk1,r,{IK},{ID},{GRF},{MODEL}\n"
        f"S02,walk1,l,{IK},{ID},{GRF},{MODEL}\n"
    )
    assert main(trials_args(trials, tmp_path / "lab")) == 0
    (tmp_path / "lab.yaml").write_text("seeds: {count: 3}\nstrides: 1\ngait: {dataset: lab}\n")
    out = tmp_path / "cmp"
    by_subject = ["--controllers", "feedforward", "--group-by", "subject", "--jobs", "1"]
    assert main(["compare", *by_subject, "--scenarios", str(tmp_path / "lab.yaml"), "--out", str(out)]) == 0
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert sorted({r["scenario"] for r in rows}) == ["lab:S01", "lab:S02"]
    assert all(math.isfinite(float(r["rmse_10_55_deg"])) for r in rows)
