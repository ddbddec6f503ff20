"""Damper fit, its inverse, the gear, and the linkage geometry and energy of eqs. 1-8."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from ankle.cli import main
from envs.damper import Damper
from envs.damper_fit import fit_damper, synthetic_bench_data
from envs.dynamics import geometry, pack_ankle_params, spring_torque, substep
from envs.env_config import DamperConfig, ServoConfig


def test_paper_damping_range_and_inverse():
    damper = Damper(DamperConfig(), ServoConfig())
    b = damper.damping_Ns_per_m([0.0, 270.0])
    assert b[0] == pytest.approx(74.41 + 310.47)
    assert b[1] == pytest.approx(74.41 * math.exp(0.02556 * 270) + 310.47)
    assert 70_000 < b[1] < 78_000  # "spans 385..74,000 N s/m"
    phi = np.linspace(0.0, 270.0, 28)
    assert damper.damper_deg_for(damper.damping_Ns_per_m(phi)) == pytest.approx(phi, abs=1e-9)


def test_gear_maps_servo_travel_onto_valve_range():
    damper = Damper(DamperConfig(), ServoConfig())
    assert damper.damper_deg_from_servo([-60.0, 0.0, 60.0]) == pytest.approx([0.0, 135.0, 270.0])
    assert damper.servo_deg_for_damper([0.0, 270.0, 400.0]) == pytest.approx([-60.0, 60.0, 60.0])


def test_transmission_is_dx_dtheta():
    for a, h in [(0.1, 0.1), (0.08, 0.12), (0.15, 0.05)]:
        for theta in np.radians([-20.0, 0.0, 10.0, 25.0]):
            eps = 1e-7
            dx = (geometry(theta + eps, a, h)[1] - geometry(theta - eps, a, h)[1]) / (2 * eps)
            assert geometry(theta, a, h)[2] == pytest.approx(dx, rel=1e-6)


def test_spring_torque_is_minus_gradient_of_spring_energy(paper_cfg):
    p = pack_ankle_params(paper_cfg.ankle, 1e-3)
    k, f0 = paper_cfg.ankle.spring_k_N_per_m, paper_cfg.ankle.preload_N

    def energy(theta: float) -> float:
        x = geometry(theta, p.link_a_m, p.link_h_m)[1]
        return 0.5 * k * x * x + f0 * x

    for theta in np.radians([-10.0, 5.0, 20.0]):
        eps = 1e-6
        assert spring_torque(theta, p) == pytest.approx(
            -(energy(theta + eps) - energy(theta - eps)) / (2 * eps), rel=1e-5
        )


def test_damper_never_adds_energy(paper_cfg):
    """Free motion (no external torque, no stops): mechanical energy only falls, and what it
    loses is what the damper reports as dissipated."""
    paper_cfg.ankle.end_stops.enabled = False
    p = pack_ankle_params(paper_cfg.ankle, 1e-3)
    k, f0, j = paper_cfg.ankle.spring_k_N_per_m, paper_cfg.ankle.preload_N, paper_cfg.ankle.inertia_kg_m2

    def energy(theta: float, omega: float) -> float:
        x = geometry(theta, p.link_a_m, p.link_h_m)[1]
        return 0.5 * j * omega**2 + 0.5 * k * x * x + f0 * x

    rng = np.random.default_rng(1)
    for b in (385.0, 5_000.0, 74_000.0):
        theta, omega = 0.2, 3.0
        e0 = energy(theta, omega)
        dissipated = 0.0
        for _ in range(300):
            theta, omega, e, _ = substep(theta, omega, 0.0, b, p)
            assert e >= 0.0
            dissipated += e
        e1 = energy(theta, omega)
        assert e1 < e0
        assert e0 - e1 == pytest.approx(dissipated, rel=0.05, abs=1e-3)
    # random states and torques, one sub-step of the project's integrator: against the same
    # step with the damper removed, damping only ever slows the ankle (never pushes it), and only
    # while it compresses the damper (extension is free: the damper is one-way)
    seen = {"compression": 0, "extension": 0}
    for theta, omega, tau in rng.uniform([-0.5, -10.0, -30.0], [0.5, 10.0, 30.0], size=(400, 3)):
        free = substep(theta, omega, tau, 0.0, p)[1]
        _, damped, e, _ = substep(theta, omega, tau, 5_000.0, p)
        g = geometry(theta, p.link_a_m, p.link_h_m)[2]
        if g * omega <= 0.0 and g * free <= 0.0:
            seen["extension"] += 1
            assert damped == free and e == 0.0
        else:
            seen["compression"] += 1
            assert abs(damped) <= abs(free) + 1e-12 and damped * free >= 0.0 and e >= 0.0
    assert min(seen.values()) > 50


def test_fit_recovers_paper_coefficients_from_noisy_data():
    data = synthetic_bench_data(np.random.default_rng(0), noise_N=2.0)
    fit = fit_damper(**data)
    assert fit.fit_A_Ns_per_m == pytest.approx(74.41, rel=0.05)
    assert fit.fit_k_per_deg == pytest.approx(0.02556, rel=0.05)
    assert fit.fit_c_Ns_per_m == pytest.approx(310.47, rel=0.05)
    assert fit.spring_k_N_per_m == pytest.approx(2000.0, rel=0.05)
    assert fit.preload_N == pytest.approx(20.0, rel=0.05)
    assert fit.r_squared > 0.99


@pytest.mark.parametrize(
    "argv, option",
    [
        (["example", "--noise-N", "nan"], "--noise-N"),
        (["example", "--noise-N", "-5"], "--noise-N"),
        (["example", "--noise-N", "inf"], "--noise-N"),
        (["example", "--seed", "-1"], "--seed"),
        (["fit", "--data", "d.csv", "--quasi-static-m-s", "-1"], "--quasi-static-m-s"),
        (["fit", "--data", "d.csv", "--quasi-static-m-s", "nan"], "--quasi-static-m-s"),
        (["fit", "--data", "d.csv", "--quasi-static-m-s", "0"], "--quasi-static-m-s"),
    ],
)
def test_damper_tools_refuse_bad_options_naming_them(tmp_path, capsys, argv, option):
    out = tmp_path / "bench.csv"
    with pytest.raises(SystemExit) as exit_:
        main(["damper", *argv, "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}: {argv[-1]}" in err.splitlines()[-1] and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("angle", ["-280", "9000"])
def test_damper_fit_refuses_an_angle_outside_the_valve_range(tmp_path, capsys, angle):
    data = tmp_path / "bench.csv"
    assert main(["damper", "example", "--out", str(data)]) == 0
    rows = list(csv.reader(data.open()))
    rows[60][0] = angle  # data row 60, among the compression strokes
    with data.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    capsys.readouterr()
    assert main(["damper", "fit", "--data", str(data), "--out", str(tmp_path / "fit")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"ankle: error: {data}: data row 60: adjustment_deg {angle} is outside the valve's range "
        "0..270 deg (damper.adjustment_max_deg)"
    )
    assert not (tmp_path / "fit").exists()


def test_damper_fit_says_how_to_apply_its_result_and_both_ways_agree(tmp_path, capsys):
    """The snippet as --config (the rest from paper.yaml) and its --set lines over paper.yaml
    give the same configuration: the fitted values, everything else the paper's."""
    from agents.project_config import load_config
    from tests.conftest import PAPER_YAML

    data = tmp_path / "bench.csv"
    assert main(["damper", "example", "--out", str(data)]) == 0
    assert main(["damper", "fit", "--data", str(data), "--out", str(tmp_path / "fit")]) == 0
    lines = capsys.readouterr().out.splitlines()
    snippet = tmp_path / "fit" / "damper_fit.yaml"
    assert lines[-2].startswith(f"apply it: --config {snippet} (the rest as configs/paper.yaml)")
    sets = lines[-1].split()
    assert sets[0] == "--set" and len(sets) == 10
    by_snippet, by_sets = load_config(snippet), load_config(PAPER_YAML, sets[1::2])
    assert by_snippet == by_sets
    assert by_snippet.damper.fit_k_per_deg == pytest.approx(0.02556, rel=0.02)
    assert by_snippet.controllers == load_config(PAPER_YAML).controllers
