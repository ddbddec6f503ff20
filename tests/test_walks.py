"""Walks (envs/walks.py): segments, transitions, standing, the random-walk chain, the
simulator's per-step truth, single and batched environments, and steady sets unchanged."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from agents.project_config import ProjectConfig
from agents.registry import make_controller
from agents.scenario_runs import load_scenario, refuse_reporting_only, run_scenario, scenario_batch
from configs.schema import ConfigError
from envs.ankle_env import SemiActiveAnkleEnv
from envs.env_config import FeedforwardConfig, FeedforwardPoint, WalkConfig
from envs.scenario_sets import ScenarioSet
from envs.simulator import S_THETA
from envs.vector_env import AnkleVectorEnv
from envs.walks import NOT_A_WALK, STRIDE_LABELS, draw_segments, expand

OLD_METRICS = (
    "rmse_10_55_deg", "rmse_stance_deg", "peak_dorsiflexion_deg", "peak_dorsiflexion_pct",
    "end_stop_hits", "servo_travel_deg", "damper_energy_J",
)
# Recorded on main at 8f9bf45, before walks existed: the first three seeds of each steady set
# under two baselines, every metric rounded to 1e-9, hashed; and 400 steps of the environment.
STEADY_DIGESTS = {
    "nominal/feedforward:sensed": "b71ccd8e1f678aab", "nominal/rule-based": "4bdc667d436bc705",
    "randomised/feedforward:sensed": "f2712f5136be7d9a", "randomised/rule-based": "9d96e7de62ce41cf",
    "held-out/feedforward:sensed": "cc96be4b147e3106", "held-out/rule-based": "09765f411193812a",
}
ENV_DIGEST = "ae9cc9f9f4f994bc"
EXAMPLE = [
    {"mode": "level", "speed_m_s": 1.2, "strides": 5}, {"mode": "ramp_ascent", "strides": 4},
    {"mode": "stand", "seconds": 3}, {"mode": "stairs_descent", "strides": 6},
    {"mode": "level", "speed_m_s": 1.6, "strides": 4},
]


def _hash(values: list) -> str:
    return hashlib.sha256(json.dumps(values).encode()).hexdigest()[:16]


def test_steady_sets_give_the_results_they_gave_before_walks() -> None:
    # the built-in schedule of 8f9bf45 (the default became paper.yaml's later, on its own)
    points = [(0.0, 0.0), (8.0, 200.0), (25.0, 230.0), (55.0, 0.0)]
    cfg = ProjectConfig()
    cfg.controllers.feedforward = FeedforwardConfig(
        points=[FeedforwardPoint(gait_pct=p, damper_deg=d) for p, d in points]
    )
    for key, expected in STEADY_DIGESTS.items():
        name, spec = key.split("/")
        scenario = load_scenario(name)
        runs = run_scenario(cfg, scenario, make_controller(spec, cfg), scenario.seed_list[:3])
        assert _hash([round(m[k], 9) for r in runs for m in r.metrics for k in OLD_METRICS]) == expected, key
        assert all(label == NOT_A_WALK for r in runs for label in r.stride_labels())


def test_steady_environment_steps_as_before_walks() -> None:
    env = SemiActiveAnkleEnv(config="paper", scenario="randomised")
    obs, _ = env.reset(seed=3)
    values = [obs.tolist()]
    for k in range(400):
        o, r, _, truncated, _ = env.step(np.array([np.sin(0.05 * k)]))
        values.append([round(float(r), 9), *np.round(o.astype(float), 5).tolist()])
        if truncated:
            env.reset()
    assert _hash(values) == ENV_DIGEST


def test_a_walk_expands_into_its_segments_joined_by_transition_strides() -> None:
    walk = WalkConfig(segments=EXAMPLE)
    labels = [s.label for s in expand(walk.segments)]
    assert labels == (
        ["level"] * 5 + ["transition"] + ["ramp_ascent"] * 4 + ["stand"] + ["stairs_descent"] * 6
        + ["transition"] + ["level"] * 4
    )
    assert load_scenario("walk-example").strides == len(labels) == 22


def test_the_simulator_keeps_each_steps_label_and_walks_each_modes_strides() -> None:
    cfg = ProjectConfig()
    scenario = load_scenario("walk-example")
    run = run_scenario(cfg, scenario, make_controller("feedforward:sensed", cfg), [0])[0]
    expected = [STRIDE_LABELS.index(s.label) for s in expand(scenario.walk)]
    assert run.stride_labels() == expected
    assert np.all(np.isin(run.label, expected))  # every control step carries its stride's label
    duration = {k: np.ptp(run.column("time_s")[run.stride == k]) for k in range(len(expected))}
    stand = expected.index(STRIDE_LABELS.index("stand"))
    assert 3.0 < duration[stand] + 0.01 < 3.5  # 3 s standing, then the lift-off's swing
    stairs = [k for k, label in enumerate(expected) if STRIDE_LABELS[label] == "stairs_descent"]
    assert np.allclose([duration[k] for k in stairs], 1.38, atol=0.02)  # Bovi's measured stair time
    slow, fast = duration[0], duration[len(expected) - 1]
    assert slow > fast  # 1.2 m/s then 1.6 m/s


def test_standing_loads_both_modules_with_little_torque_and_no_heel_strike() -> None:
    cfg = ProjectConfig()
    scenario = load_scenario("walk-example")
    run = run_scenario(cfg, scenario, make_controller("feedforward:sensed", cfg), [0])[0]
    stand = run.stride_labels().index(STRIDE_LABELS.index("stand"))
    rows = run.stride == stand
    pct, t = run.column("gait_pct")[rows], run.column("time_s")[rows]
    rear, fore, tau = (run.column(c)[rows] for c in ("force_rear_N", "force_fore_N", "tau_ext_Nm"))
    held = (t - t[0] > 0.2) & (t - t[0] < 2.8)  # after the placement, before the lift-off
    weight_N = 75.0 * 9.81
    assert np.all(rear[held] > 0.3 * weight_N) and np.all(fore[held] > 0.05 * weight_N)
    assert np.all(np.abs(tau[held]) < 2.0)
    total = rear + fore
    strikes = np.flatnonzero((total[1:] >= 50.0) & (total[:-1] < 50.0))
    assert len(strikes) == 1 and pct[strikes[0]] < 5.0  # the placement only, then seconds of none
    after = run.stride == stand + 1
    first = (run.column("force_rear_N") + run.column("force_fore_N"))[after]
    assert first[0] < 50.0 < first[:20].max()  # the first stride after standing starts at a heel strike


def test_random_walks_are_seeded_exact_in_length_and_covered() -> None:
    chain = load_scenario("walks").walk_chain
    a = draw_segments(chain, np.random.default_rng(5))
    assert a == draw_segments(chain, np.random.default_rng(5))
    assert a != draw_segments(chain, np.random.default_rng(6))
    assert len(expand(a)) >= chain.strides
    WalkConfig(segments=a)  # every transition it drew is covered by data
    modes = {s.mode for seed in range(30) for s in draw_segments(chain, np.random.default_rng(seed))}
    assert modes == {"level", "ramp_ascent", "ramp_descent", "stairs_ascent", "stairs_descent", "stand"}
    speeds = {s.speed_m_s for s in a if s.mode == "level"}
    assert len(speeds) > 1 and all(0.9 <= v <= 1.8 for v in speeds)


def test_single_and_batched_environments_walk_alike_bit_for_bit(tmp_path) -> None:
    path = tmp_path / "short.yaml"
    path.write_text(
        "seeds: {start: 0, count: 2}\nwalk_chain:\n  strides: 4\n  next:\n"
        "    level: {level: 1.0, stand: 1.0, stairs_ascent: 1.0}\n    stand: {level: 1.0}\n"
        "    stairs_ascent: {level: 1.0}\n"
        "  dwell_strides: {level: [1, 2], stairs_ascent: [1, 2]}\n  stand_seconds: [0.5, 1.0]\n"
    )
    n, steps = 3, 900  # past the end of the first walks (4 strides): episodes restart
    vec = AnkleVectorEnv(num_envs=n, config="paper", scenario=str(path))
    singles = [SemiActiveAnkleEnv(config="paper", scenario=str(path)) for _ in range(n)]
    obs = vec.reset(seed=11)[0]
    for i, env in enumerate(singles):
        assert np.array_equal(env.reset(seed=11 + i)[0], obs[i])
    assert singles[0].names == SemiActiveAnkleEnv(config="paper").names  # never told the mode
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n, 1))
        obs, rewards, _, truncated, infos = vec.step(actions)
        ends += int(truncated.sum())
        for i, env in enumerate(singles):
            o, r, _, t, _ = env.step(actions[i])
            assert r == rewards[i] and t == truncated[i]
            if t:  # the batch restarts at once and keeps the last observation aside
                assert np.array_equal(o, infos["final_obs"][i])
                o = env.reset()[0]
            assert np.array_equal(o, obs[i])
    assert ends >= n


def test_bad_walks_get_one_line_naming_the_problem(tmp_path) -> None:
    cases = {
        "[{mode: skip, strides: 3}]": "walk.0.mode",
        "[{mode: level}]": "mode=level: the segment has no length; give strides: 4",
        "[{mode: level, seconds: 2}]": "a walking segment lasts strides",
        "[{mode: stand, strides: 2}]": "a standing segment lasts seconds",
        "[{mode: ramp_ascent, strides: 2}, {mode: ramp_descent, strides: 2}]":
            "no data covers a transition from ramp_ascent to ramp_descent",
    }
    for k, (walk, expected) in enumerate(cases.items()):
        path = tmp_path / f"bad{k}.yaml"
        path.write_text(f"walk: {walk}\n")
        with pytest.raises(ConfigError) as err:
            load_scenario(str(path))
        assert expected in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ValueError, match="level speed_m_s=3.0: must lie between"):
        scenario = ScenarioSet(walk=[{"mode": "level", "speed_m_s": 3.0, "strides": 2}])
        scenario_batch(ProjectConfig(), scenario, [0])


def test_held_out_walks_are_refused_for_training() -> None:
    with pytest.raises(ConfigError, match="reporting only"):
        refuse_reporting_only("walks-held-out", "train.scenario")
    held, train = load_scenario("walks-held-out"), load_scenario("walks")
    assert not set(held.seed_list) & set(train.seed_list) & set(load_scenario("walks-validation").seed_list)
    assert held.walk_chain != train.walk_chain and held.randomisation != train.randomisation


def test_a_walk_of_one_steady_segment_walks_the_steady_strides() -> None:
    cfg = ProjectConfig()
    steady = ScenarioSet(name="steady", seeds={"start": 0, "count": 2}, strides=4)
    walk = ScenarioSet(name="walk", seeds={"start": 0, "count": 2}, walk=[{"mode": "level", "strides": 4}])
    a, b = (run_scenario(cfg, s, make_controller("feedforward", cfg)) for s in (steady, walk))
    for x, y in zip(a, b):
        assert np.array_equal(x.rows, y.rows)
    assert np.degrees(scenario_batch(cfg, walk, [0]).state[0, S_THETA]) == 0.0


@pytest.mark.slow
def test_cli_refuses_bad_walks_with_exit_2_and_compares_walks_per_mode(tmp_path, capsys) -> None:
    from ankle.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("walk: [{mode: stairs_ascent, strides: 2}, {mode: stairs_descent, strides: 2}]\n")
    good = tmp_path / "tiny.yaml"
    good.write_text(
        "seeds: {start: 0, count: 1}\nwalk: [{mode: level, strides: 1}, {mode: stairs_ascent, strides: 1}, "
        "{mode: stand, seconds: 1}]\n"
    )
    cli = ["compare", "--controllers", "feedforward", "--jobs", "1"]
    assert main([*cli, "--scenarios", str(bad), "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "no data covers a transition from stairs_ascent to stairs_descent" in err
    assert len(err.strip().splitlines()) == 1
    assert main([*cli, "--scenarios", str(good), "--out", str(tmp_path / "b")]) == 0
    summary = (tmp_path / "b" / "summary.md").read_text()
    for mode in ("level", "transition", "stairs_ascent", "stand"):
        assert f"| feedforward | {mode} | 1 |" in summary
    assert (tmp_path / "b" / "walk_tiny.png").is_file()
    header = (tmp_path / "b" / "results.csv").read_text().splitlines()[:2]
    assert "mode" in header[0].split(",") and ",level," in header[1]


def test_the_emulator_walks_a_scenario_sets_walk_and_records_each_frames_label(paper_cfg, tmp_path) -> None:
    from hardware.emulator import Emulator
    from hardware.hardware_config import HardwareConfig
    from hardware.review import read_truth

    scenario = load_scenario("walk-example")
    emulator = Emulator(paper_cfg, HardwareConfig(), seed=0, scenario=scenario)
    try:
        labels = []
        for k in range(800):  # 8 s: level, the transition stride, the ramp
            emulator._model_step(0.01 * k)
            _, truth = emulator._frame(0.01 * k, 0.0)
            emulator.truth.append((k + 1, 0.01 * k, *truth))
            labels.append(truth[3])
        names = [STRIDE_LABELS[label] for label in dict.fromkeys(labels)]
        assert names == ["level", "transition", "ramp_ascent"]
        expected = run_scenario(paper_cfg, scenario, make_controller("fixed:0", paper_cfg), [0])[0]
        first = [t[2] + t[3] for t in emulator.truth[:100]]  # the same subject and walk as compare's
        total = expected.column("force_rear_N") + expected.column("force_fore_N")
        assert np.allclose(first, total[1:101])  # each frame follows its model step
        path = tmp_path / "truth.csv"
        emulator.write_truth(path)
        assert np.array_equal(read_truth(path)[:, 5], labels)
    finally:
        emulator.close()
    legacy = tmp_path / "old.csv"
    legacy.write_text("seq,t_sent_s,force_rear_N,force_fore_N,ankle_deg\n1,0.0,1.0,2.0,0.0\n")
    assert read_truth(legacy).tolist() == [[1.0, 0.0, 1.0, 2.0, 0.0, -1.0]]


def test_the_oracle_scores_a_walks_stride_over_its_modes_window() -> None:
    from agents.oracle import stride_costs
    from agents.rollout import run_strides

    cfg = ProjectConfig()
    scenario = load_scenario("walk-example")
    batch = scenario_batch(cfg, scenario, [0])
    while STRIDE_LABELS[batch.stride_label[0]] != "ramp_ascent":
        batch.step(np.zeros(1))
    ramp = int(batch.stride_count[0])
    cost = stride_costs(batch, np.zeros((1, int(batch.steps_in_stride[0]))))[0]  # servo 0 = valve 135
    run = run_strides(scenario_batch(cfg, scenario, [0]), make_controller("fixed:135", cfg), ramp + 1)[0]
    assert cost == pytest.approx(run.metrics[ramp]["rmse_mode_deg"], abs=1e-9)
    assert cost != pytest.approx(run.metrics[ramp]["rmse_10_55_deg"], abs=1e-3)


def test_first_seeds_keeps_a_sets_first_seeds() -> None:
    held = load_scenario("walks-held-out")
    two = held.first_seeds(2)
    assert two.seed_list == held.seed_list[:2] and two.walk_chain == held.walk_chain
    assert held.first_seeds(100).seed_list == held.seed_list


def test_training_on_walks_walks_them() -> None:
    from agents.train_config import TrainConfig
    from agents.training import project_config

    cfg = project_config(TrainConfig(training_scenario="walks"))
    assert cfg.env.walk == load_scenario("walks").walk_config
    assert project_config(TrainConfig(training_scenario="randomised")).env.walk is None


def test_transition_strides_come_from_their_stated_sources() -> None:
    from envs.env_config import GaitConfig, WalkSegment
    from envs.gait import PACKED_SLICES, GaitModel
    from envs.gait_dataset import load_dataset
    from envs.walks import CAMARGO_DIR, REZNICK_DIR, StrideSpec, WalkLibrary

    library = WalkLibrary(GaitModel(GaitConfig()))

    def field(row: np.ndarray, name: str) -> np.ndarray:
        lo, hi = PACKED_SLICES[name]
        return row[lo:hi] if hi > lo + 1 else row[lo]

    level = WalkSegment(mode="level", speed_m_s=1.2, strides=1)
    fast = WalkSegment(mode="level", speed_m_s=1.6, strides=1)
    ramp, stairs = WalkSegment(mode="ramp_ascent", strides=1), WalkSegment(mode="stairs_ascent", strides=1)
    camargo, reznick = load_dataset(CAMARGO_DIR).curves, load_dataset(REZNICK_DIR).curves
    a, b = (library.curves(s, np.nan) for s in (level, ramp))
    row = library.row(StrideSpec("transition", level, ramp), np.nan)
    assert np.array_equal(field(row, "angle_deg"), camargo["transition"].angle_deg)
    assert field(row, "stride_time_s") == pytest.approx(0.5 * (a.stride_time_s + b.stride_time_s))
    row = library.row(StrideSpec("speed_change", level, fast), np.nan)
    assert np.array_equal(field(row, "moment_Nm_per_kg"), reznick["speed_change"].moment_Nm_per_kg)
    row = library.row(StrideSpec("transition", ramp, stairs), np.nan)  # a crossfade: ramp to stairs
    angle, c = field(row, "angle_deg"), library.curves(stairs, np.nan)
    assert angle[0] == b.angle_deg[0] and angle[-1] == c.angle_deg[-1]
    assert angle[50] == pytest.approx(0.5 * (b.angle_deg[50] + c.angle_deg[50]))


def test_bad_chains_get_one_line_naming_the_problem(tmp_path) -> None:
    cases = {
        "{next: {level: {ramp_ascent: 1}, ramp_ascent: {ramp_descent: 1}, ramp_descent: {level: 1}}, "
        "dwell_strides: {level: [1, 2], ramp_ascent: [1, 2], ramp_descent: [1, 2]}}":
            "next.ramp_ascent.ramp_descent: no data covers a transition from ramp_ascent to ramp_descent",
        "{next: {level: {stairs_ascent: 1}}, dwell_strides: {level: [1, 2]}}":
            "modes ['stairs_ascent'] are reached but have no next modes",
        "{next: {level: {level: 1}}}": "dwell_strides: modes ['level'] have no [fewest, most] strides",
        "{next: {level: {level: 0}}, dwell_strides: {level: [1, 2]}}": "give at least one weight, each > 0",
        "{next: {level: {level: 1}}, dwell_strides: {level: [3, 2]}}": "need 1 <= fewest <= most",
    }
    for k, (chain, expected) in enumerate(cases.items()):
        path = tmp_path / f"chain{k}.yaml"
        path.write_text(f"walk_chain: {chain}\n")
        with pytest.raises(ConfigError) as err:
            load_scenario(str(path))
        assert expected in str(err.value) and "\n" not in str(err.value), str(err.value)
