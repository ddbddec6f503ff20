"""Controllers: sensed gait phase, rule-based map, the oracle's optimum and its replay."""

from __future__ import annotations

import numpy as np
import pytest

from agents.controllers import ControllerInput, FeedforwardController
from agents.oracle import OracleController
from agents.project_config import ProjectConfig
from agents.registry import make_controller
from agents.rollout import mean_metrics, reading_of, run_strides
from agents.scenario_runs import load_scenario, run_scenario, scenario_batch
from envs.damper import Damper
from envs.env_config import PhaseEstimateConfig
from envs.phase import PhaseEstimator
from envs.simulator import AnkleBatch


def sensed_phase_errors(phase_cfg: PhaseEstimateConfig, batch: AnkleBatch, strides: int):
    """Step the batch (servo held) for `strides` strides; per step and ankle the stride, the
    true gait % and the sensed phase's error against it (% of the cycle, circular)."""
    estimator = PhaseEstimator(phase_cfg)
    estimator.reset(batch.n_envs)
    stride, true_pct, error_pct = [], [], []
    while (batch.stride_count < strides).all():
        r = reading_of(batch)
        phase = estimator.update(r.time_s, r.force_rear_N, r.force_fore_N)
        stride.append(batch.stride_count.copy())
        true_pct.append(r.gait_pct)
        error_pct.append((phase - r.gait_pct + 50.0) % 100.0 - 50.0)
        batch.step(np.full(batch.n_envs, 90.0))
    return estimator, np.array(stride), np.array(true_pct), np.array(error_pct)


def test_sensed_phase_follows_the_true_gait_clock_after_the_first_strides(paper_cfg):
    batch = AnkleBatch(paper_cfg, 1)
    batch.reset(seeds=[0])
    phase_cfg = paper_cfg.controllers.phase_estimate
    estimator, stride, true_pct, error_pct = sensed_phase_errors(phase_cfg, batch, 4)
    assert estimator.strikes[0] == 4
    assert abs(estimator.stride_time_s[0] - batch.steps_in_stride[0] * batch.control_dt_s) < 0.03
    assert np.max(np.abs(error_pct[(stride >= 2) & (true_pct < 60)])) < 3.0  # % of the gait cycle


def test_interpolated_strike_timing_removes_the_control_step_lag(paper_cfg):
    """On the paper's subject the strike read at a control step lags the true heel strike by
    about a step (0.9 % of the stride); timed where the force crosses the threshold, the sensed
    phase is within 0.2 % of the true one and the sensed schedule matches the clock's."""
    scenario = load_scenario("nominal")
    seeds = scenario.seed_list[:2]
    lag_pct, one_step_pct = {}, 0.0
    for timing in ("step", "interpolated"):
        cfg = paper_cfg.model_copy(deep=True)
        cfg.controllers.phase_estimate.strike_timing = timing
        estimator, *_, error_pct = sensed_phase_errors(
            cfg.controllers.phase_estimate, scenario_batch(cfg, scenario, seeds), 2
        )
        lag_pct[timing] = -np.nanmean(error_pct)
        one_step_pct = 100.0 * paper_cfg.integrator.control_dt_s / estimator.stride_time_s.mean()
    assert lag_pct["step"] == pytest.approx(one_step_pct, abs=0.1)
    assert abs(lag_pct["interpolated"]) < 0.2
    sensed = run_scenario(paper_cfg, scenario, make_controller("feedforward:sensed", paper_cfg), seeds)
    clock = run_scenario(paper_cfg, scenario, make_controller("feedforward", paper_cfg), seeds)
    for s, c in zip(sensed, clock):
        rmse_deg = [mean_metrics(t.metrics)["rmse_10_55_deg"] for t in (s, c)]
        assert rmse_deg[0] == pytest.approx(rmse_deg[1], abs=0.02)


def test_rule_based_maps_each_stance_label_to_its_setting(paper_cfg):
    controller = make_controller("rule-based", paper_cfg)
    controller.reset(4)
    damper = Damper(paper_cfg.damper, paper_cfg.servo)
    rules = paper_cfg.controllers.rule_based.damper_deg
    z = np.zeros(4)
    reading = ControllerInput(
        time_s=z, gait_pct=z * np.nan, force_rear_N=np.array([0.0, 500.0, 400.0, 20.0]),
        force_fore_N=np.array([0.0, 10.0, 600.0, 600.0]), theta_deg=z, theta_dot_deg_s=z,
        last_command_deg=z,
    )
    expected = [rules[k] for k in ("no-contact", "heel-strike", "dorsiflexion", "toe-off")]
    np.testing.assert_allclose(controller.act(reading), damper.servo_deg_for_damper(expected))


@pytest.mark.slow
def test_oracle_beats_every_fixed_setting_and_its_replay_matches_its_plan(paper_cfg: ProjectConfig):
    cfg = paper_cfg.model_copy(deep=True)
    o = cfg.controllers.oracle
    o.knot_spacing_pct, o.generations, o.population_per_knot, o.restarts = 10.0, 25, 4, 2
    batch = AnkleBatch(cfg, 1)
    batch.reset(seeds=[0])
    oracle = OracleController(o)
    run = run_strides(batch, oracle, 1)[0]
    achieved = run.metrics[0]["rmse_10_55_deg"]
    assert achieved == pytest.approx(oracle.report.best_rmse_deg[0][0], rel=1e-9)
    assert len(oracle.report.restart_spread_deg[0]) == 1
    for angle in (0.0, 100.0, 200.0, 270.0):
        batch.reset(seeds=[0])
        fixed = run_strides(batch, make_controller(f"fixed:{angle:g}", cfg), 1)[0]
        assert achieved < fixed.metrics[0]["rmse_10_55_deg"]


def test_unknown_controller_lists_the_valid_ones(paper_cfg):
    with pytest.raises(ValueError, match="valid: feedforward, feedforward:sensed, rule-based"):
        make_controller("pid", paper_cfg)


def test_schedule_wraps_and_nan_phase_holds_the_last_point(paper_cfg):
    ff = FeedforwardController(Damper(paper_cfg.damper, paper_cfg.servo), paper_cfg.controllers.feedforward)
    out = ff.servo_for_phase(np.array([np.nan, 99.0, 0.0]))
    assert out[0] == out[1] == ff.servo_deg[-1] and out[2] == ff.servo_deg[0]


def test_knot_projection_recovers_a_piecewise_linear_command():
    from agents.oracle import knots_to_commands, project_to_knots

    knot_pct = np.arange(0.0, 70.0 + 1e-9, 10.0)
    pct = np.linspace(0.0, 99.0, 120)
    knots = np.array([-50.0, 20.0, 55.0, -10.0, 0.0, 30.0, -60.0, 10.0])
    commands = knots_to_commands(knots[None, :], knot_pct, pct)[0]
    np.testing.assert_allclose(project_to_knots(commands, knot_pct, pct, -60.0, 60.0), knots, atol=1e-9)
    clipped = project_to_knots(commands * 3.0, knot_pct, pct, -60.0, 60.0)
    assert clipped.min() == -60.0 and clipped.max() == 60.0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal", "randomised"])
def test_oracle_is_never_worse_than_the_baselines_that_seed_it(paper_cfg: ProjectConfig, scenario):
    """The oracle is a limit: on no seed does a baseline beat it (mean over strides, as compare
    judges), even on an optimiser budget far too small to find the schedule's quality alone."""
    from agents.scenario_runs import load_scenario, run_scenario

    cfg = paper_cfg.model_copy(deep=True)
    o = cfg.controllers.oracle
    o.knot_spacing_pct, o.generations, o.population_per_knot, o.restarts, o.polish = 10.0, 5, 3, 1, False
    sc = load_scenario(scenario).model_copy(update={"strides": 2})
    seeds = sc.seed_list[:2]
    oracle_runs = run_scenario(cfg, sc, make_controller("oracle", cfg), seeds)
    for spec in o.seed_controllers:
        runs = run_scenario(cfg, sc, make_controller(spec, cfg), seeds)
        for mine, theirs in zip(oracle_runs, runs):
            mean = [np.mean([m["rmse_10_55_deg"] for m in r.metrics]) for r in (mine, theirs)]
            assert mean[0] <= mean[1] + 1e-9, spec


@pytest.mark.slow
def test_a_warm_start_plan_follows_the_schedule_where_the_window_cannot_feel_it(paper_cfg: ProjectConfig):
    """`tail: schedule` and `schedule_weight`: after the last knot the plan is the schedule's
    command, and the knots the 10-55 % window cannot feel settle near it, where the plain
    oracle leaves them anywhere; the window's RMSE stays within a little of the plain plan's."""
    from agents.scenario_runs import load_scenario, scenario_batch

    sc = load_scenario("randomised").model_copy(update={"strides": 1})
    plans, rmse = {}, {}
    for name, tail, weight in (("plain", "hold", 0.0), ("warm", "schedule", 0.02)):
        cfg = paper_cfg.model_copy(deep=True)
        o = cfg.controllers.oracle
        o.knot_spacing_pct, o.last_knot_pct, o.generations, o.population_per_knot = 10.0, 60.0, 30, 4
        o.restarts, o.polish, o.tail, o.schedule_weight = 1, False, tail, weight
        oracle = make_controller("oracle", cfg)
        batch = scenario_batch(cfg, sc, [sc.seed_list[3]])
        pct = batch.gait_pct[0, : int(batch.steps_in_stride[0])].copy()
        oracle.plan(batch, 1)
        plans[name], rmse[name] = oracle.plans[0], oracle.report.best_rmse_deg[0][0]
    batch = scenario_batch(cfg, sc, [sc.seed_list[3]])
    sched = run_strides(batch, make_controller("feedforward:sensed", cfg), 1)[0].column("servo_cmd_deg")
    np.testing.assert_allclose(plans["warm"][pct > 60.0], sched[pct > 60.0])
    late = (pct > 50.0) & (pct <= 60.0)
    distance = {k: np.abs(plans[k][late] - sched[late]).mean() for k in plans}
    assert distance["warm"] < 0.5 * distance["plain"], distance
    assert rmse["warm"] <= rmse["plain"] + 0.2


@pytest.mark.slow
def test_the_lookahead_pass_is_never_worse_than_the_greedy_plan_and_reports_what_it_runs(paper_cfg):
    """Planning each stride for its window and the next one's can only help: the greedy plan
    stands as a candidate, judged by the mean over strides; the reported RMSE per stride is
    what the replay achieves."""
    from agents.scenario_runs import load_scenario, run_scenario

    sc = load_scenario("randomised").model_copy(update={"strides": 2})
    seeds = sc.seed_list[6:8]
    means = {}
    for lookahead in (0, 1):
        cfg = paper_cfg.model_copy(deep=True)
        o = cfg.controllers.oracle
        o.knot_spacing_pct, o.generations, o.population_per_knot, o.restarts = 10.0, 8, 3, 1
        o.polish, o.lookahead_passes = False, lookahead
        oracle = make_controller("oracle", cfg)
        runs = run_scenario(cfg, sc, oracle, seeds)
        achieved = [[m["rmse_10_55_deg"] for m in r.metrics] for r in runs]
        np.testing.assert_allclose(achieved, oracle.report.best_rmse_deg, rtol=1e-9)
        means[lookahead] = np.mean(achieved, axis=1)
    assert np.all(means[1] <= means[0] + 1e-9), means
