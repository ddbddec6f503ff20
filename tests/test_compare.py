"""`ankle compare` end to end on a tiny scenario set, and `ankle bench env` on a tiny budget."""

from __future__ import annotations

import csv
import itertools
import json

import numpy as np
import pytest
import yaml
from scipy import stats

from ankle.bench_sim import bench_env
from ankle.cli import main
from ankle.compare import RESULT_COLUMNS, Comparison, expand_specs, summary_markdown, write_outputs
from ankle.seed_stats import iqm, seed_bootstrap_ci, summarise_seeds, two_way_ci
from envs.metrics import METRIC_NAMES
from tests.conftest import PAPER_YAML, ROOT


def tiny_scenario(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({
        "description": "two light and heavy subjects", "seeds": {"start": 5, "count": 3},
        "strides": 2, "randomisation": {"body_mass_kg": [50.0, 110.0]},
    }))
    return path


@pytest.mark.slow
def test_compare_writes_results_summary_plots_and_tensorboard(tmp_path, capsys):
    out, tb = tmp_path / "cmp", tmp_path / "tb"
    code = main([
        "compare", "--config", str(PAPER_YAML), "--controllers", "feedforward,rule-based,fixed:135",
        "--scenarios", f"nominal,{tiny_scenario(tmp_path)}", "--jobs", "2", "--out", str(out),
        "--set", "seed=0", "--tensorboard", str(tb),
    ])
    assert code == 0
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == RESULT_COLUMNS and RESULT_COLUMNS[4:] == ("mode", *METRIC_NAMES)
    assert len(rows) == 3 * (10 * 3 + 3 * 2)  # controllers x (nominal 10 seeds x 3 + tiny 3 x 2)
    summary = (out / "summary.md").read_text()
    assert "## nominal" in summary and "## tiny" in summary and "| fixed:135 | 3 |" in summary
    for name in ("rmse.png", "trajectories_nominal.png", "trajectories_tiny.png"):
        assert (out / name).stat().st_size > 10_000
    assert list(tb.glob("events.out.tfevents.*"))
    ff = [float(r["rmse_10_55_deg"]) for r in rows
          if r["controller"] == "feedforward" and r["scenario"] == "nominal"]
    assert max(ff) < 3.0  # the paper's Simulation 1 figure


def test_unknown_names_list_the_valid_ones(tmp_path, capsys):
    assert main(["compare", "--controllers", "pid", "--out", str(tmp_path)]) == 2
    assert "valid: feedforward, feedforward:sensed" in capsys.readouterr().err
    assert main(["compare", "--scenarios", "mars", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario set 'mars'; valid: " in err and "held-out, nominal, randomised, " in err


def test_bench_env_reports_every_subject_with_ratios():
    text = bench_env(repeats=1, single_steps=300, batch_steps=3)
    names = ("Pendulum-v1", "SemiActiveAnkle-v0", "256 envs", "1024 envs", "single, walks", "256 envs, walks")
    for name in names:
        assert name in text
    assert text.count("x\n") >= 3
    assert text.count("a walk's step costs") == 2


def test_compare_reports_the_oracle_gap_and_its_restart_agreement(tmp_path, capsys):
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump({"seeds": {"start": 0, "count": 2}, "strides": 1}))
    out = tmp_path / "cmp"
    fast = ["controllers.oracle.generations=8", "controllers.oracle.population_per_knot=3",
            "controllers.oracle.knot_spacing_pct=10", "controllers.oracle.polish=false"]
    code = main(["compare", "--controllers", "feedforward,fixed:135,oracle", "--scenarios", str(path),
                 "--jobs", "1", "--out", str(out), *[a for kv in fast for a in ("--set", kv)]])
    assert code == 0
    summary = (out / "summary.md").read_text()
    assert "Oracle optimiser: over 2 ankle-strides its restarts' best RMSE differ by" in summary
    fixed_row = next(line for line in summary.splitlines() if line.startswith("| fixed:135 |"))
    gap = float(fixed_row.split("|")[8].split("±")[0])
    assert gap > 0  # a fixed valve is worse than the oracle


@pytest.mark.parametrize("jobs", ["0", "-1"])
def test_compare_refuses_a_worker_count_below_one(tmp_path, capsys, jobs):
    assert main(["compare", "--controllers", "fixed:135", "--jobs", jobs, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"--jobs {jobs}: must be a whole number of worker processes >= 1" in err
    assert "Traceback" not in err and not (tmp_path / "results.csv").exists()


def test_the_seed_bootstrap_matches_the_exact_bootstrap_distribution():
    """Five training seeds: all 5^5 resamples enumerated give the bootstrap distribution of the
    mean exactly; the sampled percentile interval must agree with its percentiles."""
    per_seed = np.array([1.0, 2.0, 4.0, 7.0, 11.0])
    exact = np.array([np.mean(c) for c in itertools.product(per_seed, repeat=5)])
    lo, hi = seed_bootstrap_ci(per_seed, lambda x: x.mean(axis=-1), reps=20_000)
    assert lo == pytest.approx(np.percentile(exact, 2.5), abs=0.15)
    assert hi == pytest.approx(np.percentile(exact, 97.5), abs=0.15)


def test_a_subject_listed_ten_times_does_not_narrow_the_interval_over_seeds():
    """A row is one trained policy on every subject: its cells share that training. Scoring the
    same five policies on one subject, or on that subject ten times (as `nominal`'s seeds are),
    says the same about the seeds, so the interval is the same (a per-cell bootstrap of the
    (seeds, subjects) matrix narrowed it by sqrt(10))."""
    from ankle.compare import group_summary

    per_seed = np.array([3.05, 2.80, 2.71, 3.09, 2.92])
    members = [f"policy:r/seed-{k}/best" for k in range(5)]

    def summary(times: int):
        values = {m: [v] * times for m, v in zip(members, per_seed)}
        rows = synthetic_rows(values, dict.fromkeys(members, 1.0))
        return group_summary(rows, members, "s", "rmse_10_55_deg")

    once, tenfold = summary(1), summary(10)
    assert once.mean_ci == pytest.approx(tenfold.mean_ci) and once.iqm_ci == pytest.approx(tenfold.iqm_ci)
    lo, hi = once.mean_ci
    half = stats.t.ppf(0.975, 4) * per_seed.std(ddof=1) / np.sqrt(5)
    assert (lo, hi) == pytest.approx((per_seed.mean() - half, per_seed.mean() + half))


def test_the_interval_over_seeds_covers_the_method_mean_95_percent_of_the_time():
    """Simulated experiments shaped like the headline's (5 training seeds, 20 subjects: a seed
    effect, a seed x subject effect and subjects that differ 60 times more): the mean's
    interval covers the method's true mean on these subjects in about 95 % of them."""
    rng = np.random.default_rng(1)
    subjects = rng.normal(6.0, 3.0, 20)
    covered = 0
    for _ in range(400):
        scores = subjects + rng.normal(0, 0.042, (5, 1)) + rng.normal(0, 0.145, (5, 20))
        lo, hi = summarise_seeds(scores.mean(axis=1)).mean_ci
        covered += lo <= subjects.mean() <= hi
    assert 0.91 <= covered / 400 <= 0.99


def test_the_two_way_interval_resamples_subjects_and_keeps_comparisons_paired():
    """Training seeds that agree leave nothing to resample over seeds, but subjects that differ
    widely do; a policy exactly 1 deg better than the baseline on every subject is 1 deg better
    on every draw of subjects (paired), however much the subjects differ."""
    subjects = np.array([1.0, 5.0, 9.0, 20.0])
    scores = np.tile(subjects, (4, 1))
    assert summarise_seeds(scores.mean(axis=1)).mean_ci == pytest.approx((8.75, 8.75))
    lo, hi = two_way_ci(scores, {}, lambda p, r: p.mean(axis=(1, 2)))
    assert hi - lo > 5.0
    def improvement(p: np.ndarray, r: dict[str, np.ndarray]) -> np.ndarray:
        return r["base"].mean(axis=1) - p.mean(axis=(1, 2))

    assert two_way_ci(scores - 1.0, {"base": subjects}, improvement) == pytest.approx((1.0, 1.0))


def test_iqm_is_the_mean_of_the_middle_half_of_the_seeds():
    assert iqm(np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0])) == pytest.approx(3.5)
    assert iqm(np.array([2.71, 2.80, 2.92, 3.05, 9.0])) == pytest.approx(np.mean([2.80, 2.92, 3.05]))


def test_one_seed_has_no_interval():
    s = summarise_seeds(np.array([6.45]))
    assert s.mean == 6.45 and np.isnan(s.mean_ci).all() and np.isnan(s.iqm_ci).all()


def fake_bundles(tmp_path, n):
    for k in range(n):
        d = tmp_path / "run" / f"seed-{k}" / "best"
        d.mkdir(parents=True)
        (d / "bundle.json").write_text(json.dumps({}))
    (tmp_path / "run" / "seed-99" / "best").mkdir(parents=True)  # no bundle: not a member
    return str(tmp_path / "run" / "seed-*" / "best")


def test_a_policy_glob_becomes_one_group_in_seed_order(tmp_path):
    pattern = fake_bundles(tmp_path, 11)
    specs, groups = expand_specs(["feedforward", f"policy:{pattern}"])
    members = groups[f"policy:{pattern}"]
    assert specs == ["feedforward", *members] and len(members) == 11
    assert members[2].endswith("seed-2/best") and members[10].endswith("seed-10/best")
    listed, by_list = expand_specs([f"policy:r/seed-{k}/best" for k in range(3)])
    assert by_list == {"policy:r/seed-*/best": listed}
    with pytest.raises(ValueError, match="no policy bundle matches"):
        expand_specs([f"policy:{tmp_path}/none-*"])


def test_a_group_is_whole_seed_folders_each_named_once_in_seed_order():
    twice, groups = expand_specs(["policy:r/seed-1/best", "policy:r/seed-1/best"])
    assert twice == ["policy:r/seed-1/best"] and groups == {}  # one bundle is not two seeds
    _, groups = expand_specs(["policy:runs/reseed-1/best", "policy:runs/reseed-2/best"])
    assert groups == {}  # reseed-N is not a seed folder
    _, groups = expand_specs([f"policy:r/seed-{k}/best" for k in (10, 2, 1)])
    assert groups["policy:r/seed-*/best"] == [f"policy:r/seed-{k}/best" for k in (1, 2, 10)]


def synthetic_rows(values: dict[str, list[float]], travel: dict[str, float]) -> list[dict]:
    """Rows of results.csv for one scenario, one stride per seed."""
    return [
        {"controller": spec, "scenario": "s", "seed": seed, "stride": 0, "rmse_10_55_deg": v,
         "rmse_stance_deg": v, "end_stop_hits": 1.0, "servo_travel_deg": travel[spec]}
        for spec, vs in values.items()
        for seed, v in enumerate(vs)
    ]


def test_summary_gives_per_seed_mean_iqm_gap_closed_and_travel_ratio():
    members = [f"policy:r/seed-{k}/best" for k in range(3)]
    values = {"feedforward:sensed": [10.0, 12.0], "oracle": [6.0, 8.0],
              members[0]: [7.0, 9.0], members[1]: [8.0, 10.0], members[2]: [9.0, 11.0]}
    travel = {"feedforward:sensed": 200.0, "oracle": 210.0, members[0]: 220.0, members[1]: 200.0,
              members[2]: 180.0}
    specs = list(values)
    text = summary_markdown(synthetic_rows(values, travel), specs, ["s"], {"s": [0.0]},
                            {"policy:r/seed-*/best": members})
    row = next(line for line in text.splitlines() if line.startswith(f"| {members[0]} |"))
    assert row.split("|")[7].strip() == "1.10"  # travel ratio against feedforward:sensed
    assert row.split("|")[9].strip() == "75 %"  # gap 1 of 4 deg left
    section = text[text.index("### policy:r/seed-*/best: 3 training seeds"):]
    rmse = next(line for line in section.splitlines() if line.startswith("| RMSE 10-55 %"))
    assert "8.00 / 9.00 / 10.00" in rmse and "| 9.00 [" in rmse
    closed = next(line for line in section.splitlines() if line.startswith("| gap to oracle closed"))
    assert "75 / 50 / 25" in closed and "| 50 [" in closed
    assert "| seeds better than feedforward:sensed (11.00) | 3 of 3 |" in section
    ratio = next(line for line in section.splitlines() if line.startswith("| travel / "))
    assert "1.10 / 1.00 / 0.90" in ratio
    assert "If the 2 subjects were drawn again" in section
    better = next(x for x in section.splitlines() if x.startswith("- feedforward:sensed's RMSE"))
    assert "minus the policy's: 2.00 [" in better
    lo, hi = (float(v) for v in better.split("[")[1].split("]")[0].split(","))
    assert 1.0 <= lo <= 2.0 <= hi <= 3.0  # every seed is 1-3 deg better on each subject
    assert "- gap to the oracle closed from feedforward:sensed: 50 [" in section


def test_no_gap_closed_where_the_baseline_is_at_the_oracle_already():
    """A share of a gap of a few thousandths of a degree is noise (it read -493157 % once):
    below MIN_GAP_TO_ORACLE_DEG the column says "-", per controller and per seed group."""
    members = [f"policy:r/seed-{k}/best" for k in range(2)]
    base = [2.470, 2.472]
    values = {"feedforward:sensed": base, "oracle": [b - 0.001 for b in base], "rule-based": [2.68, 2.69],
              members[0]: [2.8, 2.9], members[1]: [2.7, 2.8]}
    text = summary_markdown(synthetic_rows(values, dict.fromkeys(values, 100.0)), list(values), ["s"],
                            {"s": [0.0]}, {"policy:r/seed-*/best": members})
    row = next(line for line in text.splitlines() if line.startswith("| rule-based |"))
    assert row.split("|")[9].strip() == "-"
    assert "gap to oracle closed" not in text


def test_a_controller_beating_the_oracle_is_reported_loudly(tmp_path, capsys):
    """On any seed, by more than the restart spread: `rule-based` loses on average (6.5
    against 6.0) but beats the oracle by 1 deg on one seed, which a check of means missed."""
    values = {"feedforward": [5.0, 5.0], "oracle": [6.0, 6.0], "rule-based": [5.0, 8.0],
              "fixed:135": [9.0, 5.7]}
    travel = dict.fromkeys(values, 100.0)
    comparison = Comparison(synthetic_rows(values, travel), {}, {"s": [0.2, 0.5]})
    summary = write_outputs(comparison, list(values), ["s"], tmp_path / "cmp")
    err = capsys.readouterr().err
    assert "WARNING: feedforward beats the oracle on s on 2 of 2 seeds (by up to 1.000 deg, seed 0" in err
    assert "WARNING: rule-based beats the oracle on s on 1 of 2 seeds (by up to 1.000 deg, seed 0" in err
    assert "fixed:135 beats" not in err  # 0.3 deg: within the restart spread (0.5)
    assert "> **WARNING: feedforward beats the oracle on s" in summary
    assert (tmp_path / "cmp" / "summary.md").read_text() == summary
    assert (tmp_path / "cmp" / "rmse.png").stat().st_size > 10_000


def test_trajectory_titles_name_the_subject(tmp_path, paper_cfg):
    from agents.scenario_runs import load_scenario
    from ankle.compare import describe_subject

    nominal = load_scenario("nominal")
    assert describe_subject(paper_cfg, nominal, 0) == (
        f"seed 0:\n{paper_cfg.gait.body_mass_kg:.0f} kg, Natural pace, servo latency "
        f"{1e3 * paper_cfg.servo.latency_s:.0f} ms, damping x1.00"
    )
    tiny = load_scenario(str(tiny_scenario(tmp_path)))
    masses = {describe_subject(paper_cfg, tiny, s).split("\n")[1].split(" kg")[0] for s in tiny.seed_list}
    assert len(masses) == 3  # each seed its own subject


def test_cached_units_are_reused_until_something_they_depend_on_changes(tmp_path, paper_cfg, monkeypatch):
    import ankle.compare as cmp
    from agents.scenario_runs import load_scenario

    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump({"seeds": {"start": 0, "count": 2}, "strides": 1}))
    scenario = load_scenario(str(path))
    cache = tmp_path / "cache"
    first = cmp.compare(paper_cfg, ["fixed:135", "feedforward"], [scenario], jobs=1, progress=False,
                        cache_dir=cache)
    assert len(list(cache.glob("unit-*.npz"))) == 2

    def refuse(*args):
        raise AssertionError("a cached unit ran again")

    monkeypatch.setattr(cmp, "run_unit", refuse)
    again = cmp.compare(paper_cfg, ["fixed:135", "feedforward"], [scenario], jobs=1, progress=False,
                        cache_dir=cache)
    assert again.rows == first.rows
    np.testing.assert_array_equal(again.examples["one"]["feedforward"].rows,
                                  first.examples["one"]["feedforward"].rows)
    policy_only = paper_cfg.model_copy(deep=True)  # what only a policy reads: not a baseline's key
    policy_only.env.observation.history_length = 4
    policy_only.env.reward.effort_weight_per_deg = 0.5
    policy_only.env.action.mode = "residual"
    cmp.compare(policy_only, ["fixed:135", "feedforward"], [scenario], jobs=1, progress=False,
                cache_dir=cache)
    changed = paper_cfg.model_copy(deep=True)
    changed.servo.latency_s = 0.03
    with pytest.raises(AssertionError, match="a cached unit ran again"):
        cmp.compare(changed, ["fixed:135"], [scenario], jobs=1, progress=False, cache_dir=cache)


def test_a_damaged_cache_entry_is_recomputed_and_replaced(tmp_path, paper_cfg, capsys):
    import ankle.compare as cmp
    from agents.scenario_runs import load_scenario

    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump({"seeds": {"start": 0, "count": 2}, "strides": 1}))
    scenario = load_scenario(str(path))
    cache = tmp_path / "cache"
    first = cmp.compare(paper_cfg, ["fixed:135"], [scenario], jobs=1, progress=False, cache_dir=cache)
    (entry,) = cache.glob("unit-*.npz")
    entry.write_bytes(entry.read_bytes()[:100])  # a copy cut short (a full disk, a kill mid-copy)
    again = cmp.compare(paper_cfg, ["fixed:135"], [scenario], jobs=1, progress=False, cache_dir=cache)
    out = capsys.readouterr().out
    assert again.rows == first.rows and "unreadable (refused, not an arrays-only .npz" in out
    assert "recomputing it" in out
    assert cmp.load_unit(entry) is not None  # replaced whole


def test_a_new_comparison_removes_only_what_the_last_one_wrote(tmp_path, capsys):
    """A folder holds one comparison: a plot the last comparison wrote and this one does not is
    removed; a file it did not write, or a manifest entry outside the folder, is left alone."""
    from ankle.compare import OUTPUTS_MANIFEST, replace_manifest

    out = tmp_path / "cmp"
    out.mkdir()
    outside = tmp_path / "keep.png"
    for path in (out / "results.csv", out / "trajectories_old.png", out / "notes.txt", outside):
        path.write_text("x")
    (out / OUTPUTS_MANIFEST).write_text(json.dumps(["results.csv", "trajectories_old.png", "../keep.png"]))
    replace_manifest(out, ["results.csv", "rmse.png"])
    assert not (out / "trajectories_old.png").exists()
    assert (out / "results.csv").exists() and (out / "notes.txt").exists() and outside.exists()
    assert json.loads((out / OUTPUTS_MANIFEST).read_text()) == ["results.csv", "rmse.png"]
    assert "removed 1 output(s) of the previous comparison" in capsys.readouterr().out
    (out / OUTPUTS_MANIFEST).write_text("{not json")  # a damaged manifest removes nothing
    replace_manifest(out, ["results.csv"])
    assert (out / "results.csv").exists() and (out / "notes.txt").exists()


@pytest.mark.parametrize("option", ["--controllers", "--scenarios"])
@pytest.mark.parametrize("value", [",", " , ", ""])
def test_compare_refuses_an_empty_list_naming_the_option(tmp_path, capsys, option, value):
    with pytest.raises(SystemExit) as exit_:
        main(["compare", option, value, "--out", str(tmp_path)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}: {value!r}: expected at least one comma-separated name" in err.splitlines()[-1]
    assert "Traceback" not in err and not (tmp_path / "results.csv").exists()


SINGLE_FACTOR = ROOT / "docs" / "examples" / "single-factor"
SENSOR_ERROR = {"force_noise_N", "force_offset_N", "force_drift_N_per_s"}


@pytest.mark.parametrize("name", ["damp", "lat", "mass", "sensor", "slew", "speed", "var"])
def test_each_single_factor_set_moves_one_condition_of_nominal_to_its_training_range(name):
    """docs/headline_summary.md's single-factor sets: the paper's conditions with one condition
    (the sensor's three errors as one) drawn as the training distribution draws it."""
    from agents.scenario_runs import load_scenario

    base = load_scenario(SINGLE_FACTOR / "base.yaml").randomisation
    assert base == load_scenario("nominal").randomisation
    training = load_scenario("randomised").randomisation
    varied = load_scenario(SINGLE_FACTOR / f"{name}.yaml").randomisation
    moved = {k for k in type(base).model_fields if getattr(varied, k) != getattr(base, k)}
    assert moved and (moved == SENSOR_ERROR or len(moved) == 1), moved
    assert all(getattr(varied, k) == getattr(training, k) for k in moved)


def test_gaps_are_measured_from_the_best_deployable_baseline_beside_the_sensed_schedule():
    """The best deployable baseline is the lowest mean among those the prototype can run: here
    rule-based (8.5), not the clock schedule (7.0, it reads the simulator's gait clock) nor the
    oracle or a policy. Gap closed from each, and the seeds a policy harms by > 0.2 deg."""
    members = [f"policy:r/seed-{k}/best" for k in range(2)]
    values = {"feedforward": [7.0, 7.0], "feedforward:sensed": [10.0, 12.0], "rule-based": [8.0, 9.0],
              "oracle": [5.0, 6.0], members[0]: [8.3, 9.1], members[1]: [6.0, 7.0]}
    text = summary_markdown(synthetic_rows(values, dict.fromkeys(values, 100.0)), list(values), ["s"],
                            {"s": [0.0]}, {"policy:r/seed-*/best": members})
    assert "Best deployable baseline: rule-based (8.50 deg)." in text
    header = next(line for line in text.splitlines() if line.startswith("| controller |"))
    assert header.split("|")[9:12] == [" gap closed from feedforward:sensed ",
                                       " gap closed from the best baseline (rule-based) ",
                                       " seeds worse than the best baseline (rule-based) by > 0.2 deg "]
    row = next(line for line in text.splitlines() if line.startswith(f"| {members[1]} |"))
    cells = [c.strip() for c in row.split("|")]
    assert cells[9:12] == ["82 %", "67 %", "0 of 2"]  # gap 1 of 5.5 deg, 1 of 3 deg left
    row = next(line for line in text.splitlines() if line.startswith(f"| {members[0]} |"))
    assert row.split("|")[11].strip() == "1 of 2"  # 8.3 > 8.0 + 0.2 on seed 0; 9.1 within 0.2
    assert next(line for line in text.splitlines() if line.startswith("| rule-based |")).endswith("| - | - |")
    section = text[text.index("### policy:r/seed-*/best"):]
    assert "| seeds better than rule-based (8.50) | 1 of 2 |" in section
    assert "| gap to oracle closed from rule-based [%] | -7 / 67 | 30 [" in section
    assert "| scenario seeds worse than rule-based by > 0.2 deg [%] | 50 / 0 | 25 [" in section
    assert "No harm: worse than rule-based (the best deployable baseline here) by more than 0.2 deg " \
           "on 1 of 4 (training seed, scenario seed) pairs (25 %)." in section
    assert "- gap to the oracle closed from rule-based: 30 [" in section
    assert "- gap to the oracle closed from feedforward:sensed: " in section


def test_the_best_baseline_is_never_the_oracle_a_policy_or_the_clock_schedule():
    from ankle.compare import best_baseline

    values = {"oracle": [1.0], "feedforward": [2.0], "policy:p": [1.5], "fixed:135": [9.0],
              "rule-based": [8.0]}
    rows = synthetic_rows(values, dict.fromkeys(values, 1.0))
    assert best_baseline(rows, list(values), "s") == "rule-based"
    assert best_baseline(rows, ["oracle", "policy:p"], "s") is None


def test_output_file_names_hold_no_colon(tmp_path, paper_cfg, capsys):
    """A per-condition set is named `NAME:CONDITION`; its plot is trajectories_NAME-CONDITION.png."""
    import ankle.compare as cmp
    from agents.scenario_runs import load_scenario

    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump({"seeds": {"start": 0, "count": 1}, "strides": 1}))
    scenario = load_scenario(str(path)).model_copy(update={"name": "my_subjects:S01"})
    comparison = cmp.compare(paper_cfg, ["fixed:135"], [scenario], jobs=1, progress=False)
    cmp.write_outputs(comparison, ["fixed:135"], [scenario.name], tmp_path / "cmp")
    names = sorted(p.name for p in (tmp_path / "cmp").iterdir())
    assert "trajectories_my_subjects-S01.png" in names and not any(":" in n for n in names)
    assert "## my_subjects:S01" in (tmp_path / "cmp" / "summary.md").read_text()  # the set keeps its name


def test_a_walk_set_judges_each_mode_against_its_own_best_deployable_baseline():
    """Level strides: feedforward:sensed is the best baseline (2.0); stairs: rule-based (5.0).
    The policy is judged against each by the mode window's RMSE, and harms one stairs seed."""
    members = [f"policy:r/seed-{k}/best" for k in range(2)]
    scores = {  # per controller, (level, stairs) on seeds 0 and 1
        "feedforward:sensed": [(2.0, 8.0), (2.0, 8.0)], "rule-based": [(4.0, 5.0), (4.0, 5.0)],
        "oracle": [(1.0, 3.0), (1.0, 3.0)], members[0]: [(1.5, 5.5), (1.5, 4.0)],
        members[1]: [(1.5, 4.0), (1.5, 4.0)],
    }
    rows = [
        {"controller": spec, "scenario": "w", "seed": seed, "stride": k, "mode": mode,
         "rmse_mode_deg": value[k], "rmse_10_55_deg": value[k], "foot_slap_deg_s": 0.0,
         "damper_energy_J": 0.0, "servo_travel_deg": 100.0, "rmse_stance_deg": 0.0, "end_stop_hits": 0.0}
        for spec, per_seed in scores.items() for seed, value in enumerate(per_seed)
        for k, mode in enumerate(("level", "stairs_ascent"))
    ]
    text = summary_markdown(rows, list(scores), ["w"], {"w": [0.0]}, {"policy:r/seed-*/best": members})
    level = next(x for x in text.splitlines() if x.startswith("| policy:r/seed-*/best | level |"))
    stairs = next(x for x in text.splitlines() if x.startswith("| policy:r/seed-*/best | stairs_ascent |"))
    assert [c.strip() for c in level.split("|")[3:9]] == [
        "feedforward:sensed 2.00", "1.00", "1.50", "50 %", "50 %", "0 of 4"]
    # stairs: the policy's mean 4.375; from rule-based's gap of 2: 31 %; seed 0 of seed-0 harms
    assert [c.strip() for c in stairs.split("|")[3:9]] == [
        "rule-based 5.00", "3.00", "4.38", "72 %", "31 %", "1 of 4"]
