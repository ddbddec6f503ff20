"""The integrator against scipy's Radau at tight tolerance, on the paper's equations written
out independently here (not the project's code)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from envs.gait import PCT_GRID
from envs.simulator import S_DAMPING, S_THETA, AnkleBatch


def reference_rhs(t, y, b, tau_of_t, cfg):
    """Paper eqs. 1-8 plus the end stops, straight from the text."""
    a, h = cfg.ankle.link_a_m, cfg.ankle.link_h_m
    theta, omega = y
    length = math.sqrt(a * a + h * h - 2 * a * h * math.sin(theta))
    x = math.sqrt(a * a + h * h) - length
    g = a * h * math.cos(theta) / length
    tau_s = -g * (cfg.ankle.spring_k_N_per_m * x + cfg.ankle.preload_N)
    tau_d = -b * g * g * omega if g * omega > 0 else 0.0
    stops = cfg.ankle.end_stops
    tau_stop = 0.0
    lo, hi = math.radians(stops.plantarflexion_deg), math.radians(stops.dorsiflexion_deg)
    if stops.enabled and theta < lo:
        tau_stop = stops.stiffness_Nm_per_rad * (lo - theta) - stops.damping_Nms_per_rad * omega
    elif stops.enabled and theta > hi:
        tau_stop = -stops.stiffness_Nm_per_rad * (theta - hi) - stops.damping_Nms_per_rad * omega
    return [omega, (tau_of_t(t) + tau_s + tau_d + tau_stop) / cfg.ankle.inertia_kg_m2]


def run_both(cfg, commands_deg: np.ndarray):
    """Our integrator and Radau, interval by interval with the same damping per interval."""
    batch = AnkleBatch(cfg, n_envs=1)
    batch.reset(seeds=[0])
    duration = batch.steps_in_stride[0] * batch.control_dt_s
    tau_curve = batch.gait.sample_stride(np.random.default_rng(0)).tau_ext_Nm

    def tau_of_t(t: float) -> float:
        return float(np.interp(100.0 * t / duration, PCT_GRID, tau_curve))

    ours, dampings = [math.degrees(batch.state[0, S_THETA])], []
    for cmd in commands_deg:
        batch.step(np.array([cmd]))
        ours.append(math.degrees(batch.state[0, S_THETA]))
        dampings.append(batch.state[0, S_DAMPING])
    y = [math.radians(cfg.ankle.end_stops.plantarflexion_deg), 0.0]
    ref = [math.degrees(y[0])]
    dt = batch.control_dt_s
    for k, b in enumerate(dampings):
        sol = solve_ivp(
            reference_rhs, (k * dt, (k + 1) * dt), y, method="Radau", rtol=1e-9, atol=1e-11,
            args=(b, tau_of_t, cfg), max_step=batch.integrator_dt_s,
        )
        y = sol.y[:, -1]
        ref.append(math.degrees(y[0]))
    return np.array(ours), np.array(ref), np.array(dampings)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


# Each Radau run takes ~2 s: one case stays in the fast loop, the others are marked slow.
@pytest.mark.parametrize(
    "damper_deg",
    [pytest.param(0.0, marks=pytest.mark.slow), 135.0, pytest.param(270.0, marks=pytest.mark.slow)],
)
def test_fixed_damping_matches_radau(paper_cfg, damper_deg):
    cfg = paper_cfg
    servo = damper_deg / cfg.servo.gear_ratio + cfg.servo.min_deg
    ours, ref, _ = run_both(cfg, np.full(70, servo))
    assert rmse(ours, ref) < 0.1, (damper_deg, rmse(ours, ref))
    assert np.ptp(ref) > 1.0  # the ankle really moved


@pytest.mark.slow
def test_abrupt_switching_schedule_matches_radau(paper_cfg):
    paper_cfg.servo.slew_deg_per_s = 1e6  # jumps within one control step
    paper_cfg.servo.latency_s = 0.0
    cfg = paper_cfg
    commands = np.where((np.arange(70) // 7) % 2 == 0, cfg.servo.min_deg, cfg.servo.max_deg)
    ours, ref, damping = run_both(cfg, commands)
    assert damping.max() / damping.min() > 100  # really switched min <-> max
    assert rmse(ours, ref) < 0.1, rmse(ours, ref)


@pytest.mark.slow
def test_end_stop_contact_matches_radau(paper_cfg):
    paper_cfg.ankle.end_stops.dorsiflexion_deg = 5.0  # minimum damping drives it into the stop
    cfg = paper_cfg
    ours, ref, _ = run_both(cfg, np.full(70, cfg.servo.min_deg))
    assert ref.max() > 5.0 and ref.min() < 0.0  # both stops touched
    assert rmse(ours, ref) < 0.1, rmse(ours, ref)
