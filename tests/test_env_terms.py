"""The env side of controller quality: the sensed phase, reference and history terms, encoder
velocity, residual actions, the command filter and the servo-travel reward, and that the one
observation builder and action mapping give the policy controller exactly what the env gives."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.signal import lfilter

from agents.bundle import policy_interface
from agents.policy import PolicyController
from agents.registry import make_controller
from agents.rollout import run_strides
from agents.scenario_runs import load_scenario, run_scenario, scenario_batch
from envs.encoder import VelocityEstimator
from envs.env_config import ActionConfig, EnvConfig, PhaseEstimateConfig
from envs.metrics import stride_metrics
from envs.observation import ObservationBuilder, observation_names
from envs.phase import PH_STRIKES, phase_params, phase_reset, phase_state_width, phase_update
from envs.simulator import S_THETA, S_TRAVEL
from envs.vector_env import AnkleVectorEnv

ALL_TERMS = {
    "gait_phase": True, "reference": True, "last_stride": True, "history_length": 3,
    "encoder": {"resolution_deg": 0.1, "velocity": "estimated", "velocity_time_constant_s": 0.03},
}


def reference_phase(cfg: PhaseEstimateConfig, time_s, rear, fore):
    """The sensed-phase estimator written out from its description (numpy, one ankle)."""
    last, loaded_before, intervals, out = math.nan, False, [], []
    prev_t, prev_total = math.nan, math.nan
    for t, r, f in zip(time_s, rear, fore):
        total = r + f
        loaded = total >= cfg.heel_strike_N
        rising = loaded and not loaded_before
        loaded_before = loaded
        struck = t
        if cfg.strike_timing == "interpolated" and not math.isnan(prev_t) and total > prev_total:
            crossed = prev_t + (t - prev_t) * (cfg.heel_strike_N - prev_total) / (total - prev_total)
            struck = min(max(crossed, prev_t), t)
        prev_t, prev_total = t, total
        if rising and (math.isnan(last) or struck - last >= cfg.min_stride_time_s):
            if not math.isnan(last):
                intervals = ([struck - last] + intervals)[: cfg.strides_averaged]
            last = struck
        stride = sum(intervals) / len(intervals) if intervals else cfg.initial_stride_time_s
        out.append(min(100.0 * (t - last) / stride, 99.99) if not math.isnan(last) else math.nan)
    return np.array(out)


@pytest.mark.parametrize("timing", ["interpolated", "step"])
def test_phase_estimator_follows_its_description_with_bounces_and_speed_changes(timing):
    cfg = PhaseEstimateConfig(strides_averaged=2, strike_timing=timing)
    rng = np.random.default_rng(0)
    dt = 0.01
    t, rear, fore = list(np.arange(20) * dt), [0.0] * 20, [0.0] * 20  # swing before the first strike
    now = 20 * dt
    for stride_s in rng.uniform(0.8, 1.4, 12):
        for k in range(int(stride_s / dt)):
            pct = k * dt / stride_s
            load = 700.0 if pct < 0.6 else 0.0
            if 0.03 < pct < 0.06:  # the heel bounces off: loaded again within 0.4 s, no strike
                load = 0.0
            t.append(now)
            rear.append(load * (1 - pct) + rng.normal(0, 5))
            fore.append(load * pct + rng.normal(0, 5))
            now += dt
    rear[400] = math.nan  # a lost sample reads unloaded
    row = np.zeros(phase_state_width(cfg))
    phase_reset(row)
    p = phase_params(cfg)
    ours = np.array([phase_update(row, a, b, c, p)[0] for a, b, c in zip(t, rear, fore)])
    np.testing.assert_allclose(ours, reference_phase(cfg, t, rear, fore), rtol=0, atol=1e-9)
    assert np.isnan(ours[0]) and np.nanmax(ours) == pytest.approx(99.99)
    assert row[PH_STRIKES] == 12  # one per stride: neither the bounces nor the lost sample


def run_env_rows(venv: AnkleVectorEnv, action_of) -> list[list[tuple]]:
    """Each env's first episode (stepped on the env core, which leaves finished episodes to
    the caller): (stride, gait %, theta deg, reference deg, stance %, command) per step, the
    action a function of the observation."""
    core, b = venv.core, venv.core.batch
    rows: list[list[tuple]] = [[] for _ in range(venv.num_envs)]
    live = np.ones(venv.num_envs, dtype=bool)
    while live.any():
        before = (
            b.stride_count.copy(), b.current(b.gait_pct), np.degrees(b.state[:, S_THETA]),
            b.current(b.theta_ref_deg), b.current_stance_pct.copy(),
        )
        over = core.step(np.asarray(action_of(core.obs.copy()), dtype=np.float64).reshape(-1))
        for i in np.flatnonzero(live):
            rows[i].append((*(x[i] for x in before), b.last_command_deg[i]))
        if over is not None:
            live[over] = False
    return rows


RESIDUAL_FILTER = {"filter_time_constant_s": 0.05, "filter_input": "residual"}


@pytest.mark.parametrize("residual_filter", [{}, RESIDUAL_FILTER])
def test_zero_residual_action_reproduces_feedforward_sensed(paper_cfg, residual_filter):
    """Action 0 is the baseline, command for command; a filter on the correction keeps it so
    (a command filter would lag each of the schedule's steps)."""
    scenario = load_scenario("randomised")
    seeds = scenario.seed_list[:4]
    baseline = run_scenario(paper_cfg, scenario, make_controller("feedforward:sensed", paper_cfg), seeds)
    env_cfg = paper_cfg.env.model_copy(update={
        "randomisation": scenario.randomisation, "strides_per_episode": scenario.strides,
        "action": ActionConfig(mode="residual", residual_range_deg=25.0, **residual_filter),
    })
    c = paper_cfg.controllers
    venv = AnkleVectorEnv(
        len(seeds), paper_cfg, env_cfg,
        feedforward=c.feedforward, phase=c.phase_estimate,
    )
    venv.reset(seed=list(seeds))
    rows = run_env_rows(venv, lambda obs: np.zeros((len(seeds), 1), dtype=np.float32))
    for trajectory, env_rows in zip(baseline, rows):
        table = np.array(env_rows)
        np.testing.assert_array_equal(table[:, 5], trajectory.column("servo_cmd_deg"))
        np.testing.assert_array_equal(table[:, 2], trajectory.column("theta_deg"))
        for k, expected in enumerate(trajectory.metrics):
            sel = table[:, 0] == k
            got = stride_metrics(table[sel, 1], table[sel, 2], table[sel, 3], table[sel][0, 4], 0, 0, 0)
            assert got["rmse_10_55_deg"] == expected["rmse_10_55_deg"]


class LinearActor:
    """A fixed linear policy with tanh (deterministic, uses every observation entry)."""

    def __init__(self, d: int) -> None:
        self.w = np.random.default_rng(3).normal(0.0, 0.8, (d, 1)).astype(np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.tanh(obs @ self.w)


@pytest.mark.parametrize(
    ("filter_input", "authority"),
    [("command", None), ("residual", None), ("residual", {"from_error_deg": 3.0, "full_error_deg": 6.0})],
)
def test_policy_controller_sees_and_commands_exactly_what_the_env_does(paper_cfg, filter_input, authority):
    """All new terms on, residual actions with either filter, with and without earned
    authority: the controller (compare, deploy) and the environment build the same
    observations and send the same commands."""
    paper_cfg.env.observation = paper_cfg.env.observation.model_validate(
        {**paper_cfg.env.observation.model_dump(), **ALL_TERMS}
    )
    paper_cfg.env.action = paper_cfg.env.action.model_validate(
        {"mode": "residual", "residual_range_deg": 20.0, "filter_time_constant_s": 0.02,
         "filter_input": filter_input, "authority": authority}
    )
    scenario = load_scenario("randomised")
    seeds = scenario.seed_list[:3]
    names = observation_names(paper_cfg.env.observation)
    assert len(names) == 3 * 13 and names[13] == "force_rear_kN@t-1"
    assert "theta_dot_est_rad_s" in names and "tracking_error_rad" in names
    actor = LinearActor(len(names))
    info = policy_interface(paper_cfg)
    controller = PolicyController(actor, info, None, paper_cfg)
    seen = []
    original = controller.act_on_observation
    controller.act_on_observation = lambda obs: (seen.append(obs.copy()), original(obs))[1]
    runs = run_strides(scenario_batch(paper_cfg, scenario, seeds), controller, scenario.strides)

    env_cfg = paper_cfg.env.model_copy(update={
        "randomisation": scenario.randomisation, "strides_per_episode": scenario.strides,
    })
    c = paper_cfg.controllers
    venv = AnkleVectorEnv(len(seeds), paper_cfg, env_cfg, feedforward=c.feedforward,
                          phase=c.phase_estimate)
    venv.reset(seed=list(seeds))
    env_obs = []

    def act(obs: np.ndarray) -> np.ndarray:
        env_obs.append(obs.copy())
        return actor(obs)

    rows = run_env_rows(venv, act)
    for i, (trajectory, env_rows) in enumerate(zip(runs, rows)):
        steps = len(env_rows)
        np.testing.assert_array_equal(np.array(env_rows)[:, 5], trajectory.column("servo_cmd_deg"))
        env_seen = np.array([o[i] for o in env_obs[:steps]])
        np.testing.assert_array_equal(env_seen, np.array([o[i] for o in seen[:steps]]))
    history = np.array([o[0] for o in env_obs])
    np.testing.assert_array_equal(history[1:, 13:26], history[:-1, :13])  # t-1 is the last step
    np.testing.assert_array_equal(history[0, 26:], history[0, :13])  # a new episode fills it
    peak = history[:, names.index("last_stance_peak_kN")]
    assert peak[0] == 0.0 and peak.max() > 0.4  # a whole stride's load, once one is complete
    phase = history[:, names.index("gait_phase")]
    assert phase.max() > 0.9 and (np.diff(phase) < -0.5).sum() >= scenario.strides - 1


def test_encoder_velocity_is_a_first_order_low_pass_of_the_quantised_difference():
    dt, tau, res_deg = 0.01, 0.03, 0.1
    t = np.arange(300) * dt
    theta = 0.2 * np.sin(2 * np.pi * t / 1.1)
    estimator = VelocityEstimator(dt, res_deg, tau)
    q, v = zip(*(estimator.update(np.array([x])) for x in theta))
    q, v = np.concatenate(q), np.concatenate(v)
    res = math.radians(res_deg)
    np.testing.assert_allclose(q, np.round(theta / res) * res, rtol=0, atol=1e-15)
    alpha = dt / (tau + dt)
    expected = np.concatenate([[0.0], lfilter([alpha], [1.0, alpha - 1.0], np.diff(q) / dt)])
    np.testing.assert_allclose(v, expected, rtol=1e-12, atol=1e-12)
    true_v = np.gradient(theta, dt)[20:]  # after the start-up transient, it follows the velocity
    assert np.sqrt(np.mean((v[20:] - true_v) ** 2)) < 0.3 * np.sqrt(np.mean(true_v**2))


def test_residual_action_is_bounded_around_the_schedule_and_needs_it(paper_cfg):
    env_cfg = EnvConfig(action={"mode": "residual", "residual_range_deg": 10.0})
    with pytest.raises(ValueError, match="feedforward"):
        AnkleVectorEnv(2, paper_cfg, env_cfg)
    c = paper_cfg.controllers
    ff = make_controller("feedforward:sensed", paper_cfg)
    for action in (1.0, -1.0):
        venv = AnkleVectorEnv(
            2, paper_cfg, env_cfg, feedforward=c.feedforward, phase=c.phase_estimate
        )
        venv.reset(seed=0)
        ff.reset(2)
        servo = paper_cfg.servo
        outside = np.zeros(2, dtype=int)
        for _ in range(150):
            b = venv.core.batch
            base = ff.act(make_reading(b))
            venv.step(np.full((2, 1), action, dtype=np.float32))
            wanted = base + action * 10.0
            np.testing.assert_array_equal(b.last_command_deg, np.clip(wanted, servo.min_deg, servo.max_deg))
            outside += (wanted < servo.min_deg) | (wanted > servo.max_deg)
        np.testing.assert_array_equal(venv.core.saturated, outside)  # clamped commands are counted
        assert action < 0 or outside.min() > 0  # the schedule reaches the top of the travel


def test_residual_filter_smooths_the_correction_and_passes_the_schedule_through(paper_cfg):
    """`filter_input: residual` (envs.schedule): the correction follows the first-order
    low-pass of action x range, the command is the schedule plus it, clamped to the travel,
    and the filter keeps only what the clamp let through; from schedule_alone_from_pct the
    schedule commands alone and the correction restarts from 0."""
    from envs.schedule import action_params, command_from_action, schedule_servo_deg

    dt, tau, range_deg = paper_cfg.integrator.control_dt_s, 0.05, 40.0
    cfg = ActionConfig(mode="residual", residual_range_deg=range_deg, filter_time_constant_s=tau,
                       filter_input="residual", schedule_alone_from_pct=75.0)
    p = action_params(cfg, paper_cfg.servo, paper_cfg.controllers.feedforward, dt)
    alpha = dt / (tau + dt)
    rng = np.random.default_rng(6)
    phases = np.tile(np.linspace(0.0, 99.0, 150), 2)  # two cycles: the restart after 75 %
    actions = rng.uniform(-1.0, 1.0, phases.size)
    servo = paper_cfg.servo
    last_command, correction, clamped = servo.min_deg, 0.0, 0
    for phase, action in zip(phases, actions):
        base = schedule_servo_deg(p.schedule_pct, p.schedule_servo_deg, phase)
        command, kept, saturated = command_from_action(action, phase, last_command, correction, 1.0, p)
        if phase >= 75.0:
            assert (command, kept, saturated) == (base, 0.0, False)
        else:
            filtered = correction + alpha * (action * range_deg - correction)
            expected = min(max(base + filtered, servo.min_deg), servo.max_deg)
            assert command == pytest.approx(expected, abs=1e-12)
            assert kept == pytest.approx(expected - base, abs=1e-12)  # no wind-up at the travel's ends
            assert saturated == (expected != pytest.approx(base + filtered, abs=1e-12))
            clamped += saturated
        last_command, correction = command, kept
    assert clamped > 0  # the schedule's top setting was met with a positive correction
    with pytest.raises(ValueError, match="filter_input='residual'.*mode='residual'"):
        ActionConfig(filter_time_constant_s=tau, filter_input="residual")


def test_residual_filter_goes_on_from_the_correction_really_sent(paper_cfg):
    """Where the servo was sent other than the policy asked (the deployer's safe setting or
    rate limit), the residual filter goes on from the correction applied, sent minus the
    schedule under it, as a command filter goes on from the command sent."""
    import dataclasses

    from envs.schedule import action_params, command_from_action

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.action = ActionConfig(mode="residual", residual_range_deg=40.0, **RESIDUAL_FILTER)
    info = policy_interface(cfg)
    controller = PolicyController(lambda obs: np.full((len(obs), 1), 0.5), info, None, cfg)
    p = action_params(cfg.env.action, cfg.servo, cfg.controllers.feedforward, cfg.integrator.control_dt_s)
    batch = scenario_batch(cfg, load_scenario("nominal"), [0])
    controller.reset(1)
    for _ in range(40):  # into stance, the phase known
        batch.step(controller.act(make_reading(batch)))
    kept, base = controller.last_correction_deg[0], controller.base_deg[0]
    sent_deg = 0.0  # the safe setting, not what was asked
    assert abs(sent_deg - base - kept) > 5.0
    command = controller.act(dataclasses.replace(make_reading(batch), last_command_deg=np.array([sent_deg])))
    phase = controller.builder.phase_pct[0]
    expected, _, _ = command_from_action(0.5, phase, sent_deg, sent_deg - base, 1.0, p)
    assert command[0] == pytest.approx(expected, abs=1e-9)


def make_reading(batch):
    from agents.rollout import reading_of

    return reading_of(batch)


def test_command_filter_and_servo_travel_reward(paper_cfg):
    actions = np.random.default_rng(4).uniform(-1, 1, (200, 1)).astype(np.float32)
    dt = paper_cfg.integrator.control_dt_s
    tau = 0.05

    def run(action: dict, reward: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        env_cfg = EnvConfig(strides_per_episode=5, action=action, reward=reward)
        venv = AnkleVectorEnv(1, paper_cfg, env_cfg)
        venv.reset(seed=1)
        b = venv.core.batch
        commands, rewards, travel = [], [], []
        for a in actions:
            before = b.state[0, S_TRAVEL]
            _, r, _, _, _ = venv.step(a[None])
            commands.append(b.last_command_deg[0])
            rewards.append(r[0])
            travel.append(b.state[0, S_TRAVEL] - before)
        return np.array(commands), np.array(rewards), np.array(travel)

    raw, r0, travel0 = run({}, {})
    filtered, _, travel_f = run({"filter_time_constant_s": tau}, {})
    alpha = dt / (tau + dt)
    s0 = paper_cfg.servo.min_deg  # the command before the first step
    expected = lfilter([alpha], [1.0, alpha - 1.0], raw, zi=[(1 - alpha) * s0])[0]
    np.testing.assert_allclose(filtered, expected, rtol=0, atol=1e-9)
    assert np.abs(np.diff(filtered)).sum() < 0.5 * np.abs(np.diff(raw)).sum()
    assert travel_f.sum() < 0.9 * travel0.sum()  # the servo's slew limit bounds both
    _, r1, travel1 = run({}, {"servo_travel_weight_per_deg": 0.01})
    np.testing.assert_array_equal(travel1, travel0)  # same actions, same motion
    np.testing.assert_allclose(r0 - r1, 0.01 * travel0, rtol=0, atol=1e-12)
    assert travel0.sum() > 100.0


def test_residual_cost_charges_each_degree_of_correction_and_needs_residual_actions(paper_cfg):
    actions = np.random.default_rng(5).uniform(-1, 1, (150, 1)).astype(np.float32)
    range_deg = 40.0

    def rewards(weight: float) -> np.ndarray:
        env_cfg = EnvConfig(
            action={"mode": "residual", "residual_range_deg": range_deg},
            reward={"residual_weight_per_deg": weight},
        )
        c = paper_cfg.controllers
        venv = AnkleVectorEnv(
            1, paper_cfg, env_cfg, feedforward=c.feedforward, phase=c.phase_estimate
        )
        venv.reset(seed=2)
        return np.array([venv.step(a[None])[1][0] for a in actions])

    np.testing.assert_allclose(
        rewards(0.0) - rewards(0.01), 0.01 * range_deg * np.abs(actions[:, 0]), rtol=0, atol=1e-6
    )
    with pytest.raises(ValueError, match="residual_weight_per_deg=0.01: .*action.mode=residual"):
        EnvConfig(reward={"residual_weight_per_deg": 0.01})


def test_builder_resets_one_ankle_and_keeps_the_others(paper_cfg):
    base = paper_cfg.env.observation
    obs_cfg = base.model_validate({**base.model_dump(), **ALL_TERMS})
    builder = ObservationBuilder(obs_cfg, paper_cfg, paper_cfg.controllers.phase_estimate)
    builder.reset(2)
    rng = np.random.default_rng(0)
    for k in range(120):  # a strike at step 10, then loaded
        load = 600.0 if k >= 10 else 0.0
        out = builder.build(np.full(2, k * 0.01), np.full(2, load), np.full(2, 0.5 * load),
                            rng.normal(0.1, 0.01, 2), np.zeros(2), np.zeros(2))
    builder.reset_ankles([1])
    kept = builder.state[0].copy()
    fresh = ObservationBuilder(obs_cfg, paper_cfg, paper_cfg.controllers.phase_estimate)
    fresh.reset(1)
    np.testing.assert_array_equal(builder.state[1], fresh.state[0])
    assert builder.phase_pct[0] > 0 and np.isnan(builder.phase_pct[1])
    np.testing.assert_array_equal(builder.state[0], kept)
    assert out.shape == (2, 39)


def test_a_bundle_trained_on_another_encoder_model_is_refused():
    from agents.policy import check_observation
    from configs.schema import ConfigError
    from envs.env_config import ObservationConfig

    trained = ObservationConfig(encoder={"resolution_deg": 0.1, "velocity": "estimated"})
    info = {"observation": {"names": observation_names(trained), "config": trained.model_dump(mode="json")}}
    check_observation(info, trained, "b")
    other = ObservationConfig(encoder={"resolution_deg": 0.2, "velocity": "estimated"})
    with pytest.raises(ConfigError, match="env.observation.encoder"):
        check_observation(info, other, "b")


def test_a_bundle_trained_on_another_phase_estimate_is_refused(paper_cfg):
    """The estimator is recorded in the bundle; one from before that (its strike timed at the
    step that read it) runs only where the project times strikes so too."""
    from agents.policy import check_phase_estimate
    from configs.schema import ConfigError

    phase = paper_cfg.controllers.phase_estimate
    check_phase_estimate({"phase_estimate": phase.model_dump(mode="json")}, phase, "b")
    with pytest.raises(ConfigError, match=r"phase_estimate.strike_timing='interpolated' but .*'step'"):
        check_phase_estimate({}, phase, "b")
    check_phase_estimate({}, phase.model_copy(update={"strike_timing": "step"}), "b")
    other = phase.model_copy(update={"heel_strike_N": 60.0})
    with pytest.raises(ConfigError, match="phase_estimate.heel_strike_N=60.0"):
        check_phase_estimate({"phase_estimate": phase.model_dump(mode="json")}, other, "b")


def test_checkers_pass_with_every_new_option_on():
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from envs.ankle_env import SemiActiveAnkleEnv
    from envs.env_config import FeedforwardConfig

    cfg = EnvConfig(
        observation=ALL_TERMS, reward={"servo_travel_weight_per_deg": 0.005},
        action={"mode": "residual", "residual_range_deg": 20.0, "filter_time_constant_s": 0.02,
                "schedule_alone_from_pct": 75.0},
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")  # no spec outside make
        check_env(SemiActiveAnkleEnv(env=cfg, feedforward=FeedforwardConfig()))
        sb3_check_env(SemiActiveAnkleEnv(env=cfg, feedforward=FeedforwardConfig()), warn=True)


def test_last_stride_summary_holds_the_previous_whole_strides_peak_and_error():
    """`last_stride`: from each sensed heel strike on, the stride that it closed (strike to
    strike): its peak total force, and the mean and RMS of the tracking error where its sensed
    phase lay in 10-55 %; zeros until the first whole stride."""
    from agents.project_config import load_config
    from envs.metrics import EARLY_MID_STANCE_PCT

    cfg = load_config(None)
    terms = {"gait_phase": True, "reference": True, "last_stride": True}
    obs_cfg = cfg.env.observation.model_copy(update=terms)
    builder = ObservationBuilder(obs_cfg, cfg, cfg.controllers.phase_estimate)
    names = builder.names
    rng = np.random.default_rng(4)
    dt, t, rear, fore = 0.01, [], [], []
    now = 0.0
    for stride_s in rng.uniform(0.9, 1.3, 6):
        peak = rng.uniform(500.0, 1200.0)
        for k in range(int(stride_s / dt)):
            pct = k * dt / stride_s
            load = peak * math.sin(math.pi * pct / 0.6) if pct < 0.6 else 0.0
            t.append(now)
            rear.append(load * (1 - pct))
            fore.append(load * pct)
            now += dt
    theta = rng.normal(0.0, 0.2, len(t))
    zero = np.zeros(1)
    rows = np.array([
        builder.build(np.array([a]), np.array([b]), np.array([c]), np.array([th]), zero, zero)[0]
        for a, b, c, th in zip(t, rear, fore, theta)
    ])
    phase = reference_phase(cfg.controllers.phase_estimate, t, rear, fore)
    strikes = [i for i in range(len(t)) if np.isfinite(phase[i]) and (i == 0 or not phase[i] >= phase[i - 1])]
    assert len(strikes) >= 5
    error = rows[:, names.index("tracking_error_rad")]
    total = np.array(rear) + np.array(fore)
    lo, hi = EARLY_MID_STANCE_PCT
    summary = rows[:, [names.index(n) for n in
                       ("last_stance_peak_kN", "last_stride_error_mean_rad", "last_stride_error_rms_rad")]]
    np.testing.assert_array_equal(summary[: strikes[1]], 0.0)
    for a, b, end in zip(strikes, strikes[1:], [*strikes[2:], len(t)]):
        in_window = (phase[a:b] >= lo) & (phase[a:b] <= hi)
        e = error[a:b][in_window]
        expected = [total[a:b].max() * 1e-3, e.mean(), math.sqrt(np.mean(e**2))]
        held = np.broadcast_to(expected, (end - b, 3))
        np.testing.assert_allclose(summary[b:end], held, rtol=1e-5, atol=1e-7)


def test_every_term_made_from_the_ankle_angle_is_known_to_need_it():
    """The deployer refuses a policy that needs the angle when the stream carries none; every
    term computed from the angle must say so, history included."""
    from envs.env_config import ObservationConfig
    from envs.observation import reads_ankle_angle

    no_angle = {"ankle_angle": False, "ankle_velocity": False}
    assert not reads_ankle_angle(observation_names(ObservationConfig(**no_angle, gait_phase=True)))
    for extra in ({"reference": True}, {"last_stride": True}, {"ankle_angle": True},
                  {"ankle_velocity": True, "encoder": {"velocity": "estimated"}}):
        names = observation_names(ObservationConfig(**{**no_angle, **extra}))
        assert reads_ankle_angle(names), extra
        assert reads_ankle_angle([n for n in observation_names(
            ObservationConfig(**{**no_angle, **extra}, history_length=2)) if "@" in n]), extra


def test_the_action_changes_nothing_where_the_schedule_commands_alone(paper_cfg):
    """Late in the sensed cycle the schedule commands alone: two action sequences that differ
    only there give the same commands and the same ankle; earlier, and before the first
    sensed heel strike (phase NaN), the action acts."""
    from envs.observation import O_PHASE_PCT

    env_cfg = EnvConfig(
        strides_per_episode=4, observation={"gait_phase": True},
        action={"mode": "residual", "residual_range_deg": 60.0, "schedule_alone_from_pct": 75.0},
    )
    rng = np.random.default_rng(7)
    first = rng.uniform(-1, 1, 400)
    other = rng.uniform(-1, 1, 400)

    def run(actions_for: Callable[[int, float], float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = paper_cfg.controllers
        venv = AnkleVectorEnv(
            1, paper_cfg, env_cfg, feedforward=c.feedforward, phase=c.phase_estimate
        )
        venv.reset(seed=3)
        core, commands, thetas, phases = venv.core, [], [], []
        for k in range(400):
            phase = core.obs_state[0, O_PHASE_PCT]
            venv.step(np.array([[actions_for(k, phase)]], dtype=np.float32))
            commands.append(core.batch.last_command_deg[0])
            thetas.append(core.batch.state[0, S_THETA])
            phases.append(phase)
        return np.array(commands), np.array(thetas), np.array(phases)

    base_cmd, base_theta, phase = run(lambda k, ph: first[k])
    late = phase >= 75.0
    assert 0.15 < late.mean() < 0.3 and np.isnan(phase[0])
    cmd, theta, _ = run(lambda k, ph: other[k] if ph >= 75.0 else first[k])
    np.testing.assert_array_equal(cmd, base_cmd)
    np.testing.assert_array_equal(theta, base_theta)
    ff = make_controller("feedforward:sensed", paper_cfg)
    schedule = ff.servo_for_phase(phase[late])
    np.testing.assert_allclose(base_cmd[late], schedule, atol=1e-9)
    cmd, _, _ = run(lambda k, ph: other[k] if not ph >= 75.0 else first[k])  # NaN included
    assert not np.allclose(cmd[~late], base_cmd[~late])
    assert cmd[0] != base_cmd[0]  # before the first strike the action acts


def test_the_replay_realises_the_oracles_plan_where_the_schedule_commands_alone(paper_cfg):
    """The oracle planned each stride from the state its own swing left, so the replay drives
    late swing with the plan even where the policy's command is the schedule's; the targets
    there are the plan's too."""
    from agents.pretrain import PlanRecorder
    from agents.scenario_runs import load_scenario, scenario_batch

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.observation = cfg.env.observation.model_validate({"gait_phase": True})
    cfg.env.action = cfg.env.action.model_validate(
        {"mode": "residual", "residual_range_deg": 60.0, "schedule_alone_from_pct": 75.0}
    )
    steps = np.arange(400)
    plan = 30.0 * np.sin(2 * np.pi * steps / 110.0)
    info = policy_interface(cfg)
    recorder = PlanRecorder(cfg, [plan], info)
    phases = []
    act = recorder.act

    def act_and_note_phase(reading):  # the phase the step's command was made at
        command = act(reading)
        phases.append(recorder.observer.builder.phase_pct[0])
        return command

    recorder.act = act_and_note_phase
    (run,) = run_strides(scenario_batch(cfg, load_scenario("nominal"), [0]), recorder, 2)
    late = np.array(phases) >= 75.0
    unclipped = np.abs(np.concatenate(recorder.actions)) < 1.0
    assert (late & unclipped).sum() > 30
    realised = run.column("servo_cmd_deg")
    np.testing.assert_allclose(realised[unclipped], plan[: len(realised)][unclipped], atol=1e-6)


def test_a_schedule_alone_window_in_absolute_mode_tracks_the_phase_and_needs_the_schedule(paper_cfg):
    from envs.observation import O_PHASE_PCT

    env_cfg = EnvConfig(strides_per_episode=5, action={"schedule_alone_from_pct": 75.0})
    with pytest.raises(ValueError, match="feedforward"):
        AnkleVectorEnv(1, paper_cfg, env_cfg)
    c = paper_cfg.controllers
    venv = AnkleVectorEnv(
        1, paper_cfg, env_cfg, feedforward=c.feedforward, phase=c.phase_estimate
    )
    venv.reset(seed=2)
    ff = make_controller("feedforward:sensed", paper_cfg)
    core, late = venv.core, 0
    for _ in range(250):
        phase = core.obs_state[0, O_PHASE_PCT]
        venv.step(np.array([[1.0]], dtype=np.float32))  # absolute: the servo's maximum
        if phase >= 75.0:
            late += 1
            assert core.batch.last_command_deg[0] == ff.servo_for_phase(np.array([phase]))[0]
        else:
            assert core.batch.last_command_deg[0] == paper_cfg.servo.max_deg
    assert late > 30


def test_the_replay_counts_requests_past_the_servos_travel(paper_cfg):
    """Through the 50 ms command filter, a plan that jumps across the travel asks for a request
    beyond its end, which the env clamps anyway: counted (`saturated`), and asking for the end
    itself instead (`within_travel`) takes smaller actions to the same commands; without the
    filter the same plan asks for nothing past the travel."""
    from agents.pretrain import PlanRecorder
    from agents.scenario_runs import load_scenario, scenario_batch

    counts, commands, actions = {}, {}, {}
    for filter_s, within in ((0.0, False), (0.05, False), (0.05, True)):
        cfg = paper_cfg.model_copy(deep=True)
        cfg.env.observation = cfg.env.observation.model_validate({"gait_phase": True})
        cfg.env.action = cfg.env.action.model_validate(
            {"mode": "residual", "residual_range_deg": 60.0, "filter_time_constant_s": filter_s}
        )
        servo = cfg.servo
        plan = np.where((np.arange(300) // 40) % 2, servo.max_deg, servo.min_deg)
        recorder = PlanRecorder(cfg, [plan.astype(float)], policy_interface(cfg), within_travel=within)
        (run,) = run_strides(scenario_batch(cfg, load_scenario("nominal"), [0]), recorder, 1)
        actions[filter_s, within] = np.concatenate(recorder.actions)
        assert np.all(np.abs(actions[filter_s, within]) <= 1.0)
        counts[filter_s, within], commands[filter_s, within] = recorder.saturated, run.column("servo_cmd_deg")
    assert counts[0.0, False] == 0 and counts[0.05, False] == counts[0.05, True] > 5, counts
    np.testing.assert_allclose(commands[0.05, True], commands[0.05, False], atol=1e-9)
    smaller = np.abs(actions[0.05, True]) < np.abs(actions[0.05, False]) - 1e-6
    assert smaller.any() and not (np.abs(actions[0.05, True]) > np.abs(actions[0.05, False]) + 1e-6).any()


def authority_row(strikes: float, error_rms_deg: float) -> np.ndarray:
    """An observation-state row with `strikes` sensed and that last whole stride's error."""
    from envs.observation import O_LAST_ERR_RMS, O_PHASE, observation_state_width

    row = np.zeros(observation_state_width(PhaseEstimateConfig()))
    row[O_PHASE + PH_STRIKES] = strikes
    row[O_LAST_ERR_RMS] = math.radians(error_rms_deg)
    return row


def test_earned_authority_follows_the_last_strides_tracking_error(paper_cfg):
    """0 below from_error_deg, 1 from full_error_deg, linear between; before the second whole
    stride (fewer than three strikes) the configured start; no gate: always 1."""
    from envs.schedule import action_params, residual_authority

    def params(authority: dict | None):
        action = ActionConfig(mode="residual", authority=authority)
        return action_params(action, paper_cfg.servo, paper_cfg.controllers.feedforward, 0.01)

    gate = params({"from_error_deg": 3.0, "full_error_deg": 5.0, "before_first_stride": 0.25})
    for strikes, error, expected in [(5, 2.0, 0.0), (5, 3.0, 0.0), (5, 4.0, 0.5), (5, 5.0, 1.0),
                                     (5, 9.0, 1.0), (3, 4.0, 0.5), (2, 9.0, 0.25), (1, 9.0, 0.25),
                                     (0, 0.0, 0.25)]:
        assert residual_authority(authority_row(strikes, error), gate) == pytest.approx(expected)
    assert residual_authority(authority_row(0, 0.0), params(None)) == 1.0
    with pytest.raises(ValueError, match="full_error_deg=2 must be above from_error_deg=3"):
        ActionConfig(mode="residual", authority={"from_error_deg": 3.0, "full_error_deg": 2.0})
    with pytest.raises(ValueError, match="needs mode='residual'"):
        ActionConfig(mode="absolute", authority={"from_error_deg": 3.0, "full_error_deg": 5.0})
    with pytest.raises(ValueError, match="use filter_input='residual'"):
        ActionConfig(mode="residual", filter_time_constant_s=0.05,
                     authority={"from_error_deg": 3.0, "full_error_deg": 5.0})


def test_without_authority_any_action_is_the_schedule_exactly(paper_cfg):
    """The no-harm guarantee's mechanism: a wearer whose last stride the schedule tracked
    within from_error_deg gets feedforward:sensed command for command, whatever the policy
    asks (here a policy that always asks for the most)."""
    scenario = load_scenario("nominal")
    seeds = scenario.seed_list[:2]
    baseline = run_scenario(paper_cfg, scenario, make_controller("feedforward:sensed", paper_cfg), seeds)
    env_cfg = paper_cfg.env.model_copy(update={
        "randomisation": scenario.randomisation, "strides_per_episode": scenario.strides,
        "action": ActionConfig(mode="residual", residual_range_deg=60.0, authority={
            "from_error_deg": 25.0, "full_error_deg": 30.0, "before_first_stride": 0.0}),
    })
    c = paper_cfg.controllers
    venv = AnkleVectorEnv(len(seeds), paper_cfg, env_cfg, feedforward=c.feedforward,
                          phase=c.phase_estimate)
    venv.reset(seed=list(seeds))
    rows = run_env_rows(venv, lambda obs: np.ones((len(seeds), 1), dtype=np.float32))
    for trajectory, env_rows in zip(baseline, rows):
        np.testing.assert_array_equal(np.array(env_rows)[:, 5], trajectory.column("servo_cmd_deg"))
