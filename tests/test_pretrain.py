"""Behaviour cloning of the oracle: targets in the policy's action space, subjects apart from
every scenario set, plans cached by content, and a fit that learns the oracle's corrections."""

from __future__ import annotations

import numpy as np
import pytest

from agents.bundle import policy_interface
from agents.pretrain import oracle_plans, pretrain_scenarios, target_actions
from agents.train_config import PretrainConfig
from configs.schema import ConfigError


def test_targets_are_the_actions_that_ask_for_the_oracles_commands(paper_cfg):
    oracle = np.array([-60.0, 0.0, 30.0, 60.0])
    ff = np.array([-60.0, 20.0, -30.0, 0.0])
    actions, clipped = target_actions(paper_cfg, oracle, ff)  # absolute: servo over its travel
    np.testing.assert_allclose(actions, [-1.0, 0.0, 0.5, 1.0])
    assert not clipped.any()
    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.action.mode, cfg.env.action.residual_range_deg = "residual", 40.0
    actions, clipped = target_actions(cfg, oracle, ff)  # residual: (oracle - ff) / range
    np.testing.assert_allclose(actions, [0.0, -0.5, 1.0, 1.0])
    assert clipped.sum() == 2  # 60 and 60 deg corrections exceed the 40 deg range


def test_the_dataset_meets_no_subject_of_any_scenario_set(paper_cfg):
    (scenario,) = pretrain_scenarios(paper_cfg, PretrainConfig(subjects=8))
    assert scenario.randomisation == paper_cfg.env.randomisation
    with pytest.raises(ConfigError, match="belong to the scenario set 'held-out'"):
        pretrain_scenarios(paper_cfg, PretrainConfig(seeds_start=899_990, subjects=20))
    extra = {"conditions": "nominal", "subjects": 4, "seeds_start": 600_000}
    main, paper = pretrain_scenarios(paper_cfg, PretrainConfig(subjects=8, extra_subjects=[extra]))
    assert paper.randomisation.body_mass_kg is None and paper.seed_list[0] == 600_000
    overlapping = PretrainConfig(subjects=8, extra_subjects=[{**extra, "seeds_start": 500_004}])
    with pytest.raises(ConfigError, match="'pretrain-nominal' subjects belong to the scenario set 'pretr"):
        pretrain_scenarios(paper_cfg, overlapping)
    with pytest.raises(ConfigError, match="conditions='nominl': not a scenario set"):
        pretrain_scenarios(paper_cfg, PretrainConfig(extra_subjects=[{**extra, "conditions": "nominl"}]))
    with pytest.raises(ConfigError, match="conditions='held-out': a set for reporting only"):
        pretrain_scenarios(paper_cfg, PretrainConfig(extra_subjects=[{**extra, "conditions": "held-out"}]))


def test_the_dataset_meets_no_subject_of_the_runs_own_sets_given_as_paths(paper_cfg, tmp_path):
    """An evaluation or watched set given as a YAML path is not a shipped set: its seeds are
    checked too, and `ankle train` refuses before it makes the run directory."""
    from agents.train_config import load_train_config
    from agents.training import train
    from tests.conftest import ROOT

    mine = tmp_path / "mine.yaml"
    mine.write_text("seeds: {start: 500010, count: 5}\nstrides: 1\n")
    pretrain_scenarios(paper_cfg, PretrainConfig(subjects=8))  # apart from every shipped set
    with pytest.raises(ConfigError, match="belong to the scenario set 'mine'"):
        pretrain_scenarios(paper_cfg, PretrainConfig(subjects=16), (str(mine),))
    tcfg = load_train_config(ROOT / "configs" / "train" / "headline.yaml", [f"eval.watch=[{mine}]"])
    with pytest.raises(ConfigError, match="belong to the scenario set 'mine'"):
        train(tmp_path / "run", tcfg, progress=False)
    assert not (tmp_path / "run").exists()


def test_oracle_plans_are_cached_and_reused(paper_cfg, tmp_path, monkeypatch):
    import agents.pretrain as pre

    pcfg = PretrainConfig(subjects=2, strides=1, jobs=1)
    pcfg.oracle.generations, pcfg.oracle.population_per_knot, pcfg.oracle.knot_spacing_pct = 3, 2, 10.0
    scenario = pretrain_scenarios(paper_cfg, pcfg)[0]
    plans = oracle_plans(paper_cfg, pcfg, scenario, tmp_path)
    assert len(plans) == 2 and len(list(tmp_path.glob("oracle-*.npz"))) == 1

    def refuse(*args):
        raise AssertionError("planned again")

    monkeypatch.setattr(pre, "_plan_subject", refuse)
    observed = paper_cfg.model_copy(deep=True)
    observed.env.observation.ankle_velocity = False  # what the policy sees: not in the key
    observed.env.reward.effort_weight_per_deg = 0.5
    observed.env.observation.history_length = 4
    observed.env.strides_per_episode = 5  # the dataset's subjects walk the scenario's strides
    observed.sensing.force_model.epochs = 7  # the magnetometer stack, unused by gaussian sensing
    for a, b in zip(oracle_plans(observed, pcfg, scenario, tmp_path), plans):
        np.testing.assert_array_equal(a, b)
    heavier = paper_cfg.model_copy(deep=True)
    heavier.ankle.inertia_kg_m2 = 0.02  # the dynamics: a new key
    with pytest.raises(AssertionError, match="planned again"):
        oracle_plans(heavier, pcfg, scenario, tmp_path)

    (cache,) = tmp_path.glob("oracle-*.npz")
    saved = cache.read_bytes()
    cache.write_bytes(saved[:100])  # damaged: a miss, planned anew (here by the refusing planner)
    with pytest.raises(AssertionError, match="planned again"):
        oracle_plans(paper_cfg, pcfg, scenario, tmp_path)
    cache.write_bytes(saved)

    planned: list[int] = []
    monkeypatch.setattr(pre, "_plan_subject", lambda cfg, sc, seed: planned.append(seed) or np.full(3, seed))
    more = pcfg.model_copy(update={"subjects": 3})  # one subject more: only it is planned
    grown = oracle_plans(paper_cfg, more, pretrain_scenarios(paper_cfg, more)[0], tmp_path)
    assert planned == [pcfg.seeds_start + 2] and len(list(tmp_path.glob("oracle-*.npz"))) == 1
    for a, b in zip(grown, plans):
        np.testing.assert_array_equal(a, b)
    assert oracle_plans(paper_cfg, more, pretrain_scenarios(paper_cfg, more)[0], tmp_path)[2][0] == planned[0]


@pytest.mark.slow
def test_behaviour_cloning_fits_the_oracles_commands(paper_cfg, tmp_path):
    """A fresh PPO actor cloned on a small dataset: its action error is a fraction of that of
    answering 0 (mid travel) always, and VecNormalize starts from the dataset's statistics."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.pretrain import pretrain
    from agents.train_config import TrainConfig
    from agents.training import build_model, make_training_env

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.observation.gait_phase = cfg.env.observation.reference = True
    pcfg = PretrainConfig(
        subjects=3, strides=1, jobs=1, epochs=60, batch_size=64, cache_dir=tmp_path / "cache"
    )
    pcfg.oracle.generations, pcfg.oracle.population_per_knot, pcfg.oracle.knot_spacing_pct = 5, 2, 10.0
    tcfg = TrainConfig(n_envs=2, policy_kwargs={"net_arch": [32, 32]})
    venv = VecNormalize(make_training_env(cfg, tcfg))
    model = build_model(tcfg, venv, tmp_path)
    report = pretrain(model, venv, cfg, pcfg, "ppo", 0, tmp_path)
    assert report.samples > 200 and (tmp_path / "pretrain.json").is_file()
    assert report.validation_mse < 0.5 * report.zero_action_validation_mse
    assert np.all(venv.obs_rms.count == report.samples)


def test_dagger_labels_the_learners_own_states_with_the_oracles_plan(paper_cfg, tmp_path):
    """With a learner driving (here one that always asks for 0.3 of the residual range more
    than the feedforward), the recorded
    states are the learner's (the ankle angle differs from the oracle's replay) and each is
    labelled with the action that asks for the oracle's command at that step, which in
    residual mode depends only on the sensed forces, so the labels equal the replay's."""
    from agents.bundle import bundle_info
    from agents.policy import PolicyController
    from agents.pretrain import build_dataset, merged
    from agents.train_config import TrainConfig
    from agents.training import build_model, make_training_env

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.observation.gait_phase = cfg.env.observation.reference = True
    cfg.env.action.mode, cfg.env.action.residual_range_deg = "residual", 60.0
    pcfg = PretrainConfig(subjects=2, strides=1, jobs=1, cache_dir=tmp_path)
    pcfg.oracle.generations, pcfg.oracle.population_per_knot, pcfg.oracle.knot_spacing_pct = 3, 2, 10.0
    tcfg = TrainConfig(n_envs=1, policy_kwargs={"net_arch": [8]})
    info = bundle_info(cfg, "ppo", build_model(tcfg, make_training_env(cfg, tcfg), tmp_path).policy)
    replay = build_dataset(cfg, pcfg, info, tmp_path)
    offset = PolicyController(lambda obs: np.full((len(obs), 1), 0.3), info, None, cfg, name="offset")
    own = build_dataset(cfg, pcfg, info, tmp_path, learner=offset)
    assert own.observations.shape == replay.observations.shape
    np.testing.assert_allclose(own.actions, replay.actions, atol=1e-6)
    angle = info["observation"]["names"].index("theta_rad")
    assert np.abs(own.observations[:, angle] - replay.observations[:, angle]).max() > 0.01
    both = merged(replay, own)
    assert len(both.observations) == 2 * len(replay.observations) and both.clipped == 2 * replay.clipped


def test_residual_filter_targets_realise_the_plan_through_the_policys_own_mapping(paper_cfg):
    """With the schedule alone from 75 %, the env's residual-filter memory is 0 at every heel
    strike, while the replay drives late swing with the plan from its own memory. Played back
    through the policy's own mapping (a controller answering the recorded targets), the
    targets realise the plan on every step where the action acts and no target was clipped,
    the steps right after each strike included."""
    from agents.policy import PolicyController
    from agents.pretrain import PlanRecorder
    from agents.rollout import run_strides
    from agents.scenario_runs import load_scenario, scenario_batch

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.action = cfg.env.action.model_validate(
        {"mode": "residual", "residual_range_deg": 60.0, "filter_time_constant_s": 0.02,
         "filter_input": "residual", "schedule_alone_from_pct": 75.0}
    )
    scenario = load_scenario("nominal")
    steps = np.arange(400)
    plan = 30.0 * np.sin(2 * np.pi * steps / 110.0)
    info = policy_interface(cfg)
    recorder = PlanRecorder(cfg, [plan], info)
    run_strides(scenario_batch(cfg, scenario, [0]), recorder, 3)
    targets = np.concatenate(recorder.actions)
    answered = iter(targets)
    playback = PolicyController(lambda obs: np.array([[next(answered)]]), info, None, cfg, name="playback")
    phases = []
    act = playback.act

    def act_and_note_phase(reading):
        command = act(reading)
        phases.append(playback.builder.phase_pct[0])
        return command

    playback.act = act_and_note_phase
    (run,) = run_strides(scenario_batch(cfg, scenario, [0]), playback, 3)
    realised = run.column("servo_cmd_deg")
    acting = ~(np.array(phases) >= 75.0) & (np.abs(targets) < 1.0)
    after_strike = np.flatnonzero(np.diff(np.array(phases) >= 75.0) & ~(np.array(phases[1:]) >= 75.0)) + 1
    assert len(after_strike) >= 2 and all(acting[k : k + 10].any() for k in after_strike)
    np.testing.assert_allclose(realised[acting], plan[: len(realised)][acting], atol=1e-6)


def test_the_replay_records_only_the_steps_each_plan_labels(paper_cfg):
    """One replay walks subjects whose strides differ in length, until the slowest is done;
    a faster subject then walks on, holding its plan's last command, and those steps are not
    recorded (before, a quarter of the headline's cloning data was such steps)."""
    from agents.pretrain import PlanRecorder
    from agents.registry import make_controller
    from agents.rollout import run_strides
    from agents.scenario_runs import load_scenario, scenario_batch

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.action = cfg.env.action.model_validate({"mode": "residual", "residual_range_deg": 60.0})
    scenario = load_scenario("randomised")
    seeds = scenario.seed_list[:3]
    walked = run_strides(scenario_batch(cfg, scenario, seeds), make_controller("feedforward:sensed", cfg), 1)
    steps = [len(run.rows) for run in walked]
    assert len(set(steps)) == 3  # three stride lengths
    info = policy_interface(cfg)
    recorder = PlanRecorder(cfg, [np.full(n, 10.0) for n in steps], info)
    run_strides(scenario_batch(cfg, scenario, seeds), recorder, 1)
    recorded = [len(obs) for obs in recorder.observations]
    assert len(recorded) == max(steps) and sum(recorded) == sum(steps)
    expected = [sum(step < n for n in steps) for step in range(max(steps))]
    assert recorded == expected
    assert sum(len(a) for a in recorder.actions) == sum(steps)


@pytest.mark.parametrize("filter_input", ["command", "residual"])
def test_with_a_filter_the_targets_ask_for_what_makes_the_filtered_command_the_plan(paper_cfg, filter_input):
    """The filter moves a fraction alpha toward what is asked; the replay's targets ask for
    last + (plan - last) / alpha of the command (or of the correction over the schedule), so
    the commands realised are the plan's wherever that request stays inside the residual
    range."""
    from agents.pretrain import PlanRecorder
    from agents.rollout import run_strides
    from agents.scenario_runs import load_scenario, scenario_batch

    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.action = cfg.env.action.model_validate(
        {"mode": "residual", "residual_range_deg": 60.0, "filter_time_constant_s": 0.02,
         "filter_input": filter_input}
    )
    scenario = load_scenario("nominal")
    steps = np.arange(400)
    plan = 30.0 * np.sin(2 * np.pi * steps / 110.0)  # smooth: each request within reach
    info = policy_interface(cfg)
    recorder = PlanRecorder(cfg, [plan], info)
    (run,) = run_strides(scenario_batch(cfg, scenario, [0]), recorder, 1)
    realised = run.column("servo_cmd_deg")
    unclipped = np.abs(np.concatenate(recorder.actions)) < 1.0
    if filter_input == "command":  # a request past the travel is the travel's end: not the plan
        dt = cfg.integrator.control_dt_s
        alpha = dt / (0.02 + dt)
        last = np.concatenate([[cfg.servo.min_deg], realised[:-1]])
        request = last + (plan[: len(realised)] - last) / alpha
        unclipped &= np.abs(request) <= cfg.servo.max_deg
    assert unclipped.mean() > 0.6  # the schedule's own switches ask for more than the range
    np.testing.assert_allclose(realised[unclipped], plan[: len(realised)][unclipped], atol=1e-6)


def test_mean_strides_take_the_stride_variability_out_of_every_part_of_the_dataset(paper_cfg):
    cfg = paper_cfg.model_copy(deep=True)
    cfg.env.randomisation = cfg.env.randomisation.model_validate({"stride_variability": (0.0, 1.0)})
    extra = [{"conditions": "randomised", "subjects": 2, "seeds_start": 600000}]
    varied = pretrain_scenarios(cfg, PretrainConfig(subjects=4, extra_subjects=extra))
    mean = pretrain_scenarios(cfg, PretrainConfig(subjects=4, extra_subjects=extra, mean_strides=True))
    assert [s.randomisation.stride_variability for s in varied] == [(0.0, 1.0), (0.0, 1.0)]
    assert [s.randomisation.stride_variability for s in mean] == [(0.0, 0.0), (0.0, 0.0)]
    for a, b in zip(varied, mean):  # the ranges are otherwise the same (the subjects drawn are
        # not: a fixed range draws no random number)
        assert a.randomisation.model_copy(update={"stride_variability": (0.0, 0.0)}) == b.randomisation


@pytest.mark.parametrize(("loss", "expected"), [("mse", 0.3), ("l1", 0.0)])
def test_the_clone_learns_the_mean_or_the_median_of_the_targets_at_one_state(
    paper_cfg, tmp_path, loss, expected
):
    """One state, labelled 0 on 70 % of its samples and 1 on the rest (a correction only some
    subjects need): the MSE fit answers their mean, the L1 fit their median, 0."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.pretrain import Dataset, behaviour_clone
    from agents.train_config import TrainConfig
    from agents.training import build_model, make_training_env

    tcfg = TrainConfig(n_envs=1, policy_kwargs={"net_arch": [8]})
    venv = VecNormalize(make_training_env(paper_cfg, tcfg), norm_obs=False)
    model = build_model(tcfg, venv, tmp_path)
    n = 1000
    obs = np.zeros((n, venv.observation_space.shape[0]), dtype=np.float32)
    targets = (np.arange(n) % 10 >= 7).astype(np.float32).reshape(-1, 1)
    pcfg = PretrainConfig(epochs=150, batch_size=100, learning_rate=0.01, loss=loss)
    behaviour_clone(model, venv, Dataset(obs, targets, clipped=0), pcfg, seed=0)
    action, _ = model.policy.predict(obs[:1], deterministic=True)
    assert float(action[0, 0]) == pytest.approx(expected, abs=0.05)


@pytest.mark.slow
def test_td3s_target_actor_starts_as_the_clone(paper_cfg, tmp_path):
    """TD3 bootstraps its critic through the target actor: cloned, it must be the clone, not
    the random initialisation the clone replaced."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.pretrain import pretrain
    from agents.train_config import TrainConfig
    from agents.training import build_model, make_training_env

    pcfg = PretrainConfig(subjects=2, strides=1, jobs=1, epochs=5, batch_size=64, cache_dir=tmp_path)
    pcfg.oracle.generations, pcfg.oracle.population_per_knot, pcfg.oracle.knot_spacing_pct = 3, 2, 10.0
    tcfg = TrainConfig(algorithm="td3", n_envs=2, hyperparameters={"learning_starts": 10},
                       policy_kwargs={"net_arch": [16, 16]})
    venv = VecNormalize(make_training_env(paper_cfg, tcfg))
    model = build_model(tcfg, venv, tmp_path)
    before = {k: v.clone() for k, v in model.actor.state_dict().items()}
    pretrain(model, venv, paper_cfg, pcfg, "td3", 0, tmp_path)
    cloned, target = model.actor.state_dict(), model.actor_target.state_dict()
    assert any(not (cloned[k] == before[k]).all() for k in cloned)  # the clone moved the actor
    assert all((cloned[k] == target[k]).all() for k in cloned)
