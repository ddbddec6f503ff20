"""`ankle compare`: every controller on the same scenario sets and seeds, side by side.

Work is split into units (one controller on a chunk of one scenario set's seeds) that run in
parallel processes; each unit builds the scenario's simulator, runs the controller for the
set's strides and returns one row per seed and stride. Several policy bundles of one training
method (a glob such as `policy:runs/x/seed-*/best`, or bundles whose paths differ only in a
`seed-N` folder) form a group: besides each bundle's own row, the summary gives the mean and
the interquartile mean over training seeds with 95 % intervals over the seeds, and the gap
closed with the subjects resampled as well (`ankle/seed_stats.py`). Outputs (see
`write_outputs`): results.csv, summary.md, the trajectory plots and rmse.png, and optionally
the same to TensorBoard. A controller that beats the oracle on a seed by more than its
restart spread is reported loudly: the oracle is then no limit there.
"""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import json
import multiprocessing
import os
import re
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents.atomic_dir import write_file
from agents.digest import (
    POLICY_SOURCES,
    behaviour_digest,
    config_content,
    json_digest,
    oracle_content,
    simulation_content,
    tree_digest,
)
from agents.project_config import ProjectConfig
from agents.registry import is_deployable_baseline, make_controller
from agents.rollout import Trajectory
from agents.scenario_runs import ScenarioSet, run_scenario, scenario_batch
from ankle.oracle_gap import gap_closed, gap_closed_where_defined, share_of_gap
from ankle.seed_stats import SeedSummary, summarise_seeds, t_interval, two_way_ci
from configs.schema import ConfigError
from configs.untrusted import MiB, read_npz
from envs.metrics import METRIC_NAMES
from envs.walks import NOT_A_WALK, STRIDE_LABELS

# mode: the stride's label in a walk (envs.walks.STRIDE_LABELS), empty outside walks
RESULT_COLUMNS = ("controller", "scenario", "seed", "stride", "mode", *METRIC_NAMES)
HEADLINE = "rmse_10_55_deg"
TABLE_METRICS = (HEADLINE, "rmse_stance_deg", "end_stop_hits", "servo_travel_deg")
# Oracle units are heavy (an optimisation per stride): they get one seed each.
CHUNK_SEEDS = {"oracle": 1}
MAX_CACHE_ENTRY_BYTES = 256 * MiB  # a unit's rows and one example trajectory: megabytes
SEED_FOLDER = re.compile(r"(?<=/)seed-\d+(?=/|$)")  # a whole folder name: not reseed-1
# Below this, a controller "beating" the oracle is rounding, not a failure of the optimiser.
ORACLE_TOLERANCE_DEG = 1e-6
# "No harm": a controller worse on a seed than the best deployable baseline by more than this.
NO_HARM_MARGIN_DEG = 0.2


@dataclass
class UnitResult:
    """What one worker returns: one controller on one scenario set, every seed's rows."""

    controller: str
    scenario: str
    rows: list[dict]
    example: Trajectory | None  # the first seed's run, for the trajectory plot
    restart_spread_deg: list[float]  # the oracle's: best minus worst restart, per ankle-stride


@dataclass
class Comparison:
    """What `compare` found: result rows, per scenario each controller's first-seed run and
    the oracle's restart spreads, the policy groups, and each scenario's first subject."""

    rows: list[dict]
    examples: dict[str, dict[str, Trajectory]]
    spreads: dict[str, list[float]]
    groups: dict[str, list[str]] = field(default_factory=dict)
    subjects: dict[str, str] = field(default_factory=dict)


def expand_specs(specs: list[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Controller names with policy globs expanded, and the policy groups (label -> member
    specs, in seed order): a glob's matches, or bundles whose paths differ only in `seed-N`."""
    expanded: list[str] = []
    groups: dict[str, list[str]] = {}
    for spec in specs:
        name, _, arg = spec.partition(":")
        if name == "policy" and glob.has_magic(arg):
            matches = [m for m in glob.glob(arg) if (Path(m) / "bundle.json").is_file()]
            if not matches:
                raise ValueError(f"controller {spec!r}: no policy bundle matches {arg!r}")
            members = [f"policy:{m}" for m in sorted(matches, key=_natural)]
            groups[spec] = members
            expanded += members
        else:
            expanded.append(spec)
    expanded = list(dict.fromkeys(expanded))  # a bundle named twice is one seed, not two
    by_label: dict[str, list[str]] = {}
    for spec in expanded:
        if spec.startswith("policy:") and SEED_FOLDER.search(spec) and not any(
            spec in m for m in groups.values()
        ):
            by_label.setdefault(SEED_FOLDER.sub("seed-*", spec), []).append(spec)
    groups.update({label: sorted(m, key=_natural) for label, m in by_label.items() if len(m) > 1})
    return expanded, groups


def _natural(text: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def run_unit(cfg: ProjectConfig, spec: str, scenario: ScenarioSet, seeds: list[int]) -> UnitResult:
    """One controller on some seeds of one scenario set (runs in a worker process)."""
    controller = make_controller(spec, cfg)
    runs = run_scenario(cfg, scenario, controller, seeds)
    rows = [
        {"controller": spec, "scenario": scenario.name, "seed": seed, "stride": k, "mode": label_name(label),
         **metrics}
        for seed, run in zip(seeds, runs)
        for k, (metrics, label) in enumerate(zip(run.metrics, run.stride_labels()))
    ]
    first = scenario.seed_list[0]
    report = controller.report
    spread = [v for per_ankle in report.restart_spread_deg for v in per_ankle] if report else []
    return UnitResult(spec, scenario.name, rows, runs[0] if seeds[0] == first else None, spread)


UNIT_FORMAT = 2  # 2: rows carry the stride's mode, examples their labels


def unit_key(cfg: ProjectConfig, spec: str, scenario: ScenarioSet, seeds: list[int], simulation: str) -> str:
    """What a unit's result depends on: configuration, controller (the oracle by its code, a
    bundle by its files and the policy code), scenario, seeds and what the simulation does
    (`agents/digest.py`)."""
    name, _, arg = spec.partition(":")
    content = {
        "format": UNIT_FORMAT, "spec": spec,
        "config": config_content(cfg) if name == "policy" else simulation_content(cfg),
        "scenario": scenario.model_dump(mode="json"), "seeds": seeds, "simulation": simulation,
    }
    if name == "oracle":
        content["oracle"] = oracle_content()
    if name == "policy":
        content["bundle"] = tree_digest((".",), root=Path(arg))
        content["policy_source"] = tree_digest(POLICY_SOURCES)
    return json_digest(content)


def save_unit(result: UnitResult, path: Path) -> None:
    """A unit's result as npz (no pickle), written atomically."""
    arrays = {
        "meta": np.array(json.dumps({
            "controller": result.controller, "scenario": result.scenario, "rows": result.rows,
            "metrics": result.example.metrics if result.example else None,
        })),
        "spread": np.asarray(result.restart_spread_deg, dtype=float),
    }
    if result.example is not None:
        arrays["example_rows"], arrays["example_stride"] = result.example.rows, result.example.stride
        if result.example.label is not None:
            arrays["example_label"] = result.example.label
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_unit(path: Path) -> UnitResult | None:
    """A cached unit, or None (said in one line) when the file is damaged: a cache entry that
    cannot be read is a miss, recomputed and replaced, not the end of the comparison."""
    try:
        data = read_npz(path, f"cache entry {path}", MAX_CACHE_ENTRY_BYTES)  # bounded, no pickle
        meta = json.loads(str(data["meta"]))
        example = None
        if meta["metrics"] is not None:
            label = data.get("example_label", None)
            example = Trajectory(data["example_rows"], data["example_stride"], meta["metrics"], label)
        spread = data["spread"].tolist()
        return UnitResult(meta["controller"], meta["scenario"], meta["rows"], example, spread)
    except (OSError, KeyError, TypeError, ValueError, RecursionError) as exc:
        why = str(exc).removeprefix(f"cache entry {path}: ") if isinstance(exc, ConfigError) else ""
        why = why or type(exc).__name__
        print(f"compare: cache entry {path} unreadable ({why}); recomputing it", flush=True)
        return None


def label_name(label: int) -> str:
    """A stride's mode in results.csv: its walk label's name, empty outside walks."""
    return "" if label == NOT_A_WALK else STRIDE_LABELS[label]


# What the oracle minimises on a walk's strides: the RMSE over each one's mode window.
WALK_ORACLE_METRIC = "rmse_mode_deg"
MODE_METRICS = ("rmse_mode_deg", HEADLINE, "foot_slap_deg_s", "damper_energy_J", "servo_travel_deg")


def mode_lines(
    rows: list[dict], specs: list[str], scenario: str, groups: dict[str, list[str]] | None = None
) -> list[str]:
    """summary.md's table per mode of a walk set (none for steady sets): each controller's
    mean over all strides of that mode or kind of transition, on every seed."""
    mine = [r for r in rows if r["scenario"] == scenario and r.get("mode")]
    modes = [m for m in STRIDE_LABELS if any(r["mode"] == m for r in mine)]
    if not modes:
        return []
    lines = [
        "Per mode (mean over every stride of the mode on all seeds; RMSE mode window: 10-55 % for "
        "level walking and speed changes, the same share of the stride's own stance for the other "
        "modes, standing and transition strides; docs/walks.md):",
        "",
        "| controller | mode | strides | RMSE mode window [deg] | RMSE 10-55 % [deg] | foot slap [deg/s] "
        "| damper energy [J] | servo travel [deg] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for spec in specs:
        for mode in modes:
            sel = [r for r in mine if r["controller"] == spec and r["mode"] == mode]
            if sel:
                means = [np.nanmean([float(r[m]) for r in sel]) for m in MODE_METRICS]
                cells = " | ".join(f"{v:.2f}" if k < 2 else f"{v:.1f}" for k, v in enumerate(means))
                lines.append(f"| {spec} | {mode} | {len(sel)} | {cells} |")
    return [*lines, "", *mode_judgement(rows, specs, scenario, modes, groups or {})]


def mode_judgement(
    rows: list[dict], specs: list[str], scenario: str, modes: list[str], groups: dict[str, list[str]]
) -> list[str]:
    """Per mode of a walk, each policy (a group as one: its seeds pooled) against the mode's
    best deployable baseline by the RMSE over the mode window (what the oracle minimises on a
    walk): the gap closed from it and from feedforward:sensed, and the no-harm count."""
    grouped = {m for members in groups.values() for m in members}
    judged = {**groups, **{s: [s] for s in specs if s.startswith("policy:") and s not in grouped}}
    if not judged:
        return []
    metric, baseline = WALK_ORACLE_METRIC, baseline_of(specs)
    lines = [
        f"Per mode against the mode's best deployable baseline (RMSE mode window; a group's seeds "
        f"pooled; harm: scenario seeds worse than that baseline by more than {NO_HARM_MARGIN_DEG:g} deg):",
        "",
        f"| policy | mode | best deployable baseline [deg] | oracle [deg] | policy [deg] "
        f"| gap closed from {baseline} | gap closed from the best | seeds worse than the best |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def mean(scores: dict[int, float]) -> float:
        return float(np.mean(list(scores.values())))

    for label, members in judged.items():
        for mode in modes:
            best = best_baseline(rows, specs, scenario, metric, mode)
            runs = [per_seed(rows, m, scenario, metric, mode) for m in members]
            if best is None or not all(runs):
                continue
            best_scores = per_seed(rows, best, scenario, metric, mode)
            oracle = per_seed(rows, "oracle", scenario, metric, mode)
            policy = float(np.mean([mean(r) for r in runs]))
            closed = []
            for reference in (baseline, best):
                base = per_seed(rows, reference, scenario, metric, mode)
                share = gap_closed(policy, mean(base), mean(oracle)) if base and oracle else None
                closed.append("-" if share is None else f"{100.0 * share:.0f} %")
            worse, n = (sum(v) for v in zip(*(harmed_seeds(r, best_scores) for r in runs)))
            lines.append(
                f"| {label} | {mode} | {best} {mean(best_scores):.2f} | "
                f"{f'{mean(oracle):.2f}' if oracle else '-'} | {policy:.2f} | {' | '.join(closed)} | "
                f"{worse} of {n} |"
            )
    return [*lines, ""]


def plan_units(specs: list[str], scenarios: list[ScenarioSet]) -> list[tuple[str, ScenarioSet, list[int]]]:
    units = []
    for scenario in scenarios:
        seeds = scenario.seed_list
        for spec in specs:
            chunk = CHUNK_SEEDS.get(spec.partition(":")[0], len(seeds))
            units += [(spec, scenario, seeds[k : k + chunk]) for k in range(0, len(seeds), chunk)]
    return units


def describe_subject(cfg: ProjectConfig, scenario: ScenarioSet, seed: int) -> str:
    """The subject of one seed in words (two lines), for plot titles."""
    batch = scenario_batch(cfg, scenario, [seed])
    s = batch.subjects
    speed = float(s.walking_speed_m_s[0])
    task = batch.gait.conditions[s.condition[0]] if s.condition[0] >= 0 else batch.gait.cfg.task
    pace = f"{speed:.2f} m/s" if np.isfinite(speed) else f"{task} pace"
    if scenario.walk_config is not None:
        pace = f"a walk of {scenario.strides} strides"
    return (
        f"seed {seed}:\n{s.body_mass_kg[0]:.0f} kg, {pace}, servo latency "
        f"{1e3 * s.servo_latency_s[0]:.0f} ms, damping x{s.damping_scale[0]:.2f}"
    )


def compare(
    cfg: ProjectConfig,
    specs: list[str],
    scenarios: list[ScenarioSet],
    jobs: int = 2,
    progress: bool = True,
    cache_dir: Path | None = None,
) -> Comparison:
    """Run every controller (policy globs expanded) on every scenario set; with `cache_dir`,
    each unit's result is stored there and reused while everything it depends on is
    unchanged (`unit_key`), so an interrupted or repeated comparison redoes only what is new."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"--jobs {jobs}: must be a whole number of worker processes >= 1")
    specs, groups = expand_specs(specs)
    for spec in specs:
        make_controller(spec, cfg)  # bad names fail now, before any work starts
    units = plan_units(specs, scenarios)
    simulation = {s.name: behaviour_digest(cfg, s) for s in scenarios} if cache_dir is not None else {}
    paths = [
        Path(cache_dir) / f"unit-{unit_key(cfg, *unit, simulation[unit[1].name])}.npz"
        if cache_dir is not None else None
        for unit in units
    ]
    cached = {k: load_unit(p) for k, p in enumerate(paths) if p is not None and p.is_file()}
    done = {k: unit for k, unit in cached.items() if unit is not None}
    todo = [k for k in range(len(units)) if k not in done]
    bar = tqdm(total=len(units), initial=len(done), desc="compare", unit="unit", disable=not progress)

    def finished(k: int, result: UnitResult) -> None:
        done[k] = result
        if paths[k] is not None:
            save_unit(result, paths[k])
        bar.update()

    try:
        if jobs == 1:
            for k in todo:
                finished(k, run_unit(cfg, *units[k]))
        else:
            # spawn, not fork: a forked child of a process that has run torch can deadlock. Not
            # tqdm's process_map: it hands the workers tqdm's lock, made in the default (fork)
            # context, which a spawn pool refuses with a RuntimeError.
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
                futures = {pool.submit(run_unit, cfg, *units[k]): k for k in todo}
                try:
                    for future in as_completed(futures):  # the bar moves as units finish, in any order
                        finished(futures[future], future.result())
                except BaseException:  # a unit failed (a policy's NaN): stop now, not after the rest
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    finally:
        bar.close()  # before any error line, not after it
    results = [done[k] for k in range(len(units))]
    comparison = Comparison([row for r in results for row in r.rows], {}, {}, groups)
    for r in results:
        if r.example is not None:
            comparison.examples.setdefault(r.scenario, {})[r.controller] = r.example
        comparison.spreads.setdefault(r.scenario, []).extend(r.restart_spread_deg)
    for scenario in scenarios:
        comparison.subjects[scenario.name] = describe_subject(cfg, scenario, scenario.seed_list[0])
    return comparison


def interval95(values: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of its 95 % t-interval (0 for a single value: the seeds column says so)."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean())
    lo, _ = t_interval(values)
    return mean, (mean - lo) if np.isfinite(lo) else 0.0


def per_seed(
    rows: list[dict], controller: str, scenario: str, metric: str, mode: str | None = None
) -> dict[int, float]:
    """Each seed's mean over its strides (the seeds are the independent samples); with `mode`,
    over its strides of that mode of a walk only (seeds without one are left out)."""
    by_seed: dict[int, list[float]] = {}
    for r in rows:
        if r["controller"] == controller and r["scenario"] == scenario and mode in (None, r.get("mode")):
            by_seed.setdefault(int(r["seed"]), []).append(float(r[metric]))
    return {s: float(np.mean(v)) for s, v in sorted(by_seed.items())}


def baseline_of(specs: list[str]) -> str:
    """The schedule gaps and travel are measured against: sensed phase if run, else the clock."""
    return "feedforward:sensed" if "feedforward:sensed" in specs else "feedforward"


def oracle_warnings(rows: list[dict], specs: list[str], scenario_names: list[str],
                    spreads: dict[str, list[float]]) -> list[str]:
    """One line per controller and scenario set that beats the oracle on some seed by more
    than the oracle's largest restart spread there: the oracle is meant as a limit seed by
    seed (the gap closed divides by it), so a mean that hides such seeds is no excuse."""
    if "oracle" not in specs:
        return []
    lines = []
    for name in scenario_names:
        walked = any(r.get("mode") for r in rows if r["scenario"] == name)
        metric = WALK_ORACLE_METRIC if walked else HEADLINE
        oracle = per_seed(rows, "oracle", name, metric)
        if not oracle:
            continue
        allowance = max(spreads.get(name) or [0.0]) + ORACLE_TOLERANCE_DEG
        for spec in specs:
            mine = per_seed(rows, spec, name, metric)
            if spec == "oracle" or not mine:
                continue
            beaten = {s: mine[s] - oracle[s] for s in mine if s in oracle and mine[s] < oracle[s] - allowance}
            if beaten:
                worst = min(beaten, key=beaten.__getitem__)
                lines.append(
                    f"WARNING: {spec} beats the oracle on {name} on {len(beaten)} of {len(mine)} seeds "
                    f"(by up to {-beaten[worst]:.3f} deg, seed {worst}; its restart spread is "
                    f"{allowance:.3f}): the oracle is no limit there; raise "
                    "controllers.oracle.lookahead_passes, generations or restarts, or refine its knots"
                )
    return lines


def group_scores(rows: list[dict], members: list[str], scenario: str, metric: str) -> np.ndarray:
    """(training seeds, scenario seeds) matrix of a group's per-seed means."""
    return np.array([list(per_seed(rows, m, scenario, metric).values()) for m in members])


def group_summary(rows: list[dict], members: list[str], scenario: str, metric: str) -> SeedSummary | None:
    """The group's aggregates over its training seeds, each seed's score its mean over the
    scenario seeds (None where the group did not run on this set)."""
    scores = group_scores(rows, members, scenario, metric)
    return summarise_seeds(scores.mean(axis=1)) if scores.size else None


def two_way_lines(rows: list[dict], members: list[str], scenario: str, baselines: list[str]) -> list[str]:
    """What the gap closed and the improvement on each baseline would be on subjects drawn
    again: training seeds and subjects resampled, the baselines and oracle on the same draw."""
    scores = group_scores(rows, members, scenario, HEADLINE)
    seeds = list(per_seed(rows, members[0], scenario, HEADLINE))
    base = {b: per_seed(rows, b, scenario, HEADLINE) for b in baselines}
    base = {b: v for b, v in base.items() if list(v) == seeds}
    if len(members) < 2 or not base:
        return []
    reference = {b: np.array(list(v.values())) for b, v in base.items()}
    oracle = per_seed(rows, "oracle", scenario, HEADLINE)
    has_oracle = list(oracle) == seeds
    if has_oracle:
        reference["oracle"] = np.array(list(oracle.values()))

    def estimate(statistic: Callable) -> tuple[float, float, float]:  # these subjects, then redrawn
        value = float(statistic(scores[None], {k: v[None] for k, v in reference.items()})[0])
        return (value, *two_way_ci(scores, reference, statistic))

    lines = []
    for name in base:
        def improvement(p: np.ndarray, r: dict[str, np.ndarray], name: str = name) -> np.ndarray:
            return r[name].mean(axis=1) - p.mean(axis=(1, 2))  # p: (reps, seeds, subjects)

        def closed(p: np.ndarray, r: dict[str, np.ndarray], name: str = name) -> np.ndarray:
            return 100.0 * gap_closed_where_defined(
                p.mean(axis=(1, 2)), r[name].mean(axis=1), r["oracle"].mean(axis=1)
            )

        value, lo, hi = estimate(improvement)
        lines.append(f"- {name}'s RMSE 10-55 % minus the policy's: {value:.2f} [{lo:.2f}, {hi:.2f}] deg")
        if has_oracle:
            value, lo, hi = estimate(closed)
            if np.isfinite(value) and np.isfinite(lo):
                lines.append(f"- gap to the oracle closed from {name}: {value:.0f} [{lo:.0f}, {hi:.0f}] %")
    return [
        f"If the {len(seeds)} subjects were drawn again (training seeds and subjects resampled, "
        f"{' and '.join(base)} and the oracle on the same subjects; 95 % bootstrap):",
        "",
        *lines,
        "",
    ]


def best_baseline(
    rows: list[dict], specs: list[str], scenario: str, metric: str = HEADLINE, mode: str | None = None
) -> str | None:
    """The deployable baseline (`is_deployable_baseline`) with the lowest mean RMSE 10-55 %
    (or `metric`, on one `mode`'s strides) over this set's seeds: what could be fitted instead
    of a policy (None if none ran)."""
    means = {}
    for spec in specs:
        scores = per_seed(rows, spec, scenario, metric, mode) if is_deployable_baseline(spec) else {}
        if scores:
            means[spec] = float(np.mean(list(scores.values())))
    return min(means, key=means.__getitem__) if means else None


def harmed_seeds(mine: dict[int, float], best: dict[int, float]) -> tuple[int, int]:
    """Of the seeds both ran, how many a controller is worse on than the best baseline by more
    than NO_HARM_MARGIN_DEG, and how many both ran."""
    shared = [s for s in mine if s in best]
    return sum(mine[s] > best[s] + NO_HARM_MARGIN_DEG for s in shared), len(shared)


def group_section(
    rows: list[dict], label: str, members: list[str], scenario: str, specs: list[str]
) -> list[str]:
    """summary.md's lines for one policy group on one scenario set."""
    baseline = baseline_of(specs)
    best = best_baseline(rows, specs, scenario)
    rmse = group_summary(rows, members, scenario, HEADLINE)
    travel = group_summary(rows, members, scenario, "servo_travel_deg")
    if rmse is None or travel is None:
        return []
    seeds_label = ", ".join(m.removeprefix("policy:") for m in members)

    lines = [
        f"### {label}: {len(members)} training seeds",
        "",
        f"Seeds: {seeds_label}. Each training seed's score is its mean over the set's "
        f"{len(per_seed(rows, members[0], scenario, HEADLINE))} scenario seeds; the mean over "
        "training seeds with its 95 % t-interval, and their interquartile mean (IQM) with a 95 % "
        "bootstrap over whole training seeds. Both intervals hold these subjects fixed.",
        "",
        "| measure | per training seed | mean [95 % CI] | IQM [95 % CI] |",
        "|---|---|---|---|",
        "| RMSE 10-55 % [deg] | " + " | ".join(_seed_cells(rmse)) + " |",
        "| servo travel / stride [deg] | " + " | ".join(_seed_cells(travel, fmt="{:.0f}")) + " |",
    ]
    base_travel = per_seed(rows, baseline, scenario, "servo_travel_deg")
    if base_travel:
        ratio_scale = 1.0 / float(np.mean(list(base_travel.values())))
        lines.append(f"| travel / {baseline}'s | " + " | ".join(_seed_cells(travel, ratio_scale)) + " |")
    compared = [b for b in dict.fromkeys([baseline, best]) if b and per_seed(rows, b, scenario, HEADLINE)]
    lines += _baseline_rows(rows, rmse, len(members), scenario, compared)
    harm_row, harm_line = _harm_lines(rows, members, scenario, best)
    lines += [*harm_row, *harm_line, ""]
    return lines + two_way_lines(rows, members, scenario, compared)


def _seed_cells(s: SeedSummary, scale: float = 1.0, fmt: str = "{:.2f}") -> list[str]:
    """A group table's cells: the training seeds' values, the mean and the IQM with intervals."""

    def bounds(interval: tuple[float, float]) -> str:
        if not np.all(np.isfinite(interval)):
            return ""
        lo, hi = sorted((interval[0] * scale, interval[1] * scale))
        return f" [{fmt.format(lo)}, {fmt.format(hi)}]"

    return [
        " / ".join(fmt.format(v * scale) for v in s.per_seed),
        fmt.format(s.mean * scale) + bounds(s.mean_ci),
        fmt.format(s.iqm * scale) + bounds(s.iqm_ci),
    ]


def _baseline_rows(
    rows: list[dict], rmse: SeedSummary, n_members: int, scenario: str, compared: list[str]
) -> list[str]:
    """Per baseline compared: the training seeds better than it and, with the oracle in the
    run, the share of its gap to the oracle they close."""
    lines = []
    oracle = per_seed(rows, "oracle", scenario, HEADLINE)
    for name in compared:
        base = per_seed(rows, name, scenario, HEADLINE)
        base_mean = float(np.mean(list(base.values())))
        better = sum(v < base_mean for v in rmse.per_seed)
        lines.append(f"| seeds better than {name} ({base_mean:.2f}) | {better} of {n_members} | | |")
        if oracle:
            shares = gap_closed(np.array(rmse.per_seed), base_mean, float(np.mean(list(oracle.values()))))
            if shares is not None:
                closed = summarise_seeds(100.0 * shares)
                cells = " | ".join(_seed_cells(closed, fmt="{:.0f}"))
                lines.append(f"| gap to oracle closed from {name} [%] | {cells} |")
    return lines


def _harm_lines(
    rows: list[dict], members: list[str], scenario: str, best: str | None
) -> tuple[list[str], list[str]]:
    """The no-harm table row (per training seed) and the pooled no-harm line (none without a
    best deployable baseline)."""
    if best is None:
        return [], []
    best_scores = per_seed(rows, best, scenario, HEADLINE)
    harmed = [harmed_seeds(per_seed(rows, m, scenario, HEADLINE), best_scores) for m in members]
    shares = summarise_seeds([100.0 * worse / max(n, 1) for worse, n in harmed])
    row = (
        f"| scenario seeds worse than {best} by > {NO_HARM_MARGIN_DEG:g} deg [%] | "
        + " | ".join(_seed_cells(shares, fmt="{:.0f}")) + " |"
    )
    worse, n = (sum(v) for v in zip(*harmed))
    line = [
        "",
        f"No harm: worse than {best} (the best deployable baseline here) by more than "
        f"{NO_HARM_MARGIN_DEG:g} deg on {worse} of {n} (training seed, scenario seed) pairs "
        f"({100.0 * worse / max(n, 1):.0f} %).",
    ]
    return [row], line


def summary_markdown(
    rows: list[dict],
    specs: list[str],
    scenario_names: list[str],
    spreads: dict[str, list[float]] | None = None,
    groups: dict[str, list[str]] | None = None,
    warnings: list[str] | None = None,
) -> str:
    baseline = baseline_of(specs)
    lines = [
        "# Controller comparison",
        "",
        "Mean over seeds (each seed averaged over its strides) with the 95 % t-interval. "
        "Gap to oracle: the paired difference in RMSE 10-55 % to the oracle on the same "
        f"seeds; gap closed: the share of a baseline's gap that a controller closes, from {baseline} "
        "and from the set's best deployable baseline (the lowest mean RMSE among the baselines the "
        "prototype can run: never the oracle, a policy or the clock schedule, which reads the "
        f"simulator's gait clock); harm: the seeds on which a controller is worse than that best "
        f"baseline by more than {NO_HARM_MARGIN_DEG:g} deg; travel ratio: servo travel per stride "
        f"over {baseline}'s.",
        "",
    ]
    for warning in warnings or []:
        lines += [f"> **{warning}**", ""]
    for name in scenario_names:
        lines += [f"## {name}", "", *scenario_table(rows, specs, name, baseline)]
        spread = (spreads or {}).get(name)
        if spread:
            lines += [
                "",
                f"Oracle optimiser: over {len(spread)} ankle-strides its restarts' best RMSE "
                f"differ by {np.mean(spread):.3f} deg on average, {np.max(spread):.3f} deg at most.",
            ]
        lines.append("")
        lines += mode_lines(rows, specs, name, groups)
        for label, members in (groups or {}).items():
            lines += group_section(rows, label, members, name, specs)
    return "\n".join(lines)


def scenario_table(rows: list[dict], specs: list[str], name: str, baseline: str) -> list[str]:
    """One scenario set's table in summary.md: a row per controller, and which baseline is the
    best deployable one there."""
    oracle = per_seed(rows, "oracle", name, HEADLINE) if "oracle" in specs else {}
    best = best_baseline(rows, specs, name)
    best_scores = per_seed(rows, best, name, HEADLINE) if best else {}
    best_label = f"the best baseline ({best})" if best else "the best baseline"
    lines = []
    if best:
        lines += [
            f"Best deployable baseline: {best} ({np.mean(list(best_scores.values())):.2f} deg).",
            "",
        ]
    lines += [
        "| controller | seeds | RMSE 10-55 % [deg] | RMSE stance [deg] | end-stop hits "
        f"| servo travel [deg] | travel ratio | gap to oracle [deg] | gap closed from {baseline} "
        f"| gap closed from {best_label} | seeds worse than {best_label} by > {NO_HARM_MARGIN_DEG:g} deg |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    base_travel = per_seed(rows, baseline, name, "servo_travel_deg")
    for spec in specs:
        head = per_seed(rows, spec, name, HEADLINE)
        if not head:
            continue
        cells = []
        for metric in TABLE_METRICS:
            mean, half = interval95(np.array(list(per_seed(rows, spec, name, metric).values())))
            cells.append(f"{mean:.2f} ± {half:.2f}")
        ratio = "-"
        if base_travel:
            travel = np.mean(list(per_seed(rows, spec, name, "servo_travel_deg").values()))
            ratio = f"{travel / np.mean(list(base_travel.values())):.2f}"
        gap, closed = "-", ["-", "-"]
        if oracle and spec != "oracle":
            mean, half = interval95(np.array([head[s] - oracle[s] for s in head]))
            gap = f"{mean:.2f} ± {half:.2f}"
            for k, reference in enumerate((baseline, best)):
                base = per_seed(rows, reference, name, HEADLINE) if reference else {}
                if base and spec != reference:
                    # paired gaps: the controller's on its seeds, the baseline's on its own
                    share = share_of_gap(mean, float(np.mean([base[s] - oracle[s] for s in base])))
                    if share is not None:
                        closed[k] = f"{100.0 * share:.0f} %"
        harm = "-"
        if best_scores and spec not in (best, "oracle"):
            worse, n = harmed_seeds(head, best_scores)
            harm = f"{worse} of {n}"
        lines.append(
            f"| {spec} | {len(head)} | " + " | ".join(cells)
            + f" | {ratio} | {gap} | {' | '.join(closed)} | {harm} |"
        )
    return lines


def write_results_csv(rows: list[dict], path: Path) -> None:
    """results.csv, replaced atomically (a reader or a kill never leaves half a table)."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=RESULT_COLUMNS)
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    write_file(path, text.getvalue())


def bar_stats(
    rows: list[dict], specs: list[str], name: str, groups: dict[str, list[str]]
) -> dict[str, tuple[float, float, float, list[float]]]:
    """Per bar of rmse.png: mean, interval low and high, and the dots (a group's seeds)."""
    grouped = {m for members in groups.values() for m in members}
    bars: dict[str, tuple[float, float, float, list[float]]] = {}
    for spec in specs:
        values = list(per_seed(rows, spec, name, HEADLINE).values())
        if spec not in grouped and values:
            mean, half = interval95(np.array(values))
            bars[spec] = (mean, mean - half, mean + half, [])
    for label, members in groups.items():
        s = group_summary(rows, members, name, HEADLINE)
        if s is not None:
            lo, hi = s.mean_ci if np.all(np.isfinite(s.mean_ci)) else (s.mean, s.mean)
            bars[label] = (s.mean, lo, hi, s.per_seed)
    return bars


def file_safe(name: str) -> str:
    """A scenario set's name as part of a file name: a per-condition set `my_subjects:S01`
    becomes `my_subjects-S01` (a colon is no file name on Windows, nor after scp host:)."""
    return re.sub(r"[^\w.-]", "-", name)


def write_outputs(
    comparison: Comparison,
    specs: list[str],
    scenario_names: list[str],  # ScenarioSet.name of each set, in order
    out: Path,
    tensorboard: Path | None = None,
) -> str:
    """results.csv, summary.md, trajectories_SCENARIO.png, rmse.png (+ TensorBoard); warnings
    that a controller beats the oracle also go to stderr."""
    from agents.plots import rmse_figure, save, trajectory_figure, walk_run_figure

    rows, groups = comparison.rows, comparison.groups
    specs, _ = expand_specs(specs)
    out.mkdir(parents=True, exist_ok=True)
    write_results_csv(rows, out / "results.csv")
    warnings = oracle_warnings(rows, specs, scenario_names, comparison.spreads)
    for warning in warnings:
        print(warning, file=sys.stderr, flush=True)
    summary = summary_markdown(rows, specs, scenario_names, comparison.spreads, groups, warnings)
    write_file(out / "summary.md", summary)
    later_seeds = {m for members in groups.values() for m in members[1:]}  # one run per group
    figures = {
        f"trajectories_{file_safe(name)}": trajectory_figure(
            {k: v for k, v in comparison.examples[name].items() if k not in later_seeds},
            title=f"{name}, first stride of {comparison.subjects.get(name, 'the first seed')}",
        )
        for name in scenario_names
        if name in comparison.examples
    }
    for name in scenario_names:  # a walk's first seed, whole, as one figure
        walked = {k: v for k, v in comparison.examples.get(name, {}).items()
                  if k not in later_seeds and v.label is not None and np.any(v.label != NOT_A_WALK)}
        if walked:
            figures[f"walk_{name}"] = walk_run_figure(walked, f"{name}, {comparison.subjects.get(name, '')}")
    bars = {name: bar_stats(rows, specs, name, groups) for name in scenario_names}
    figures["rmse"] = rmse_figure(bars)
    if tensorboard is not None:
        write_tensorboard(tensorboard, rows, specs, scenario_names, groups, figures, summary)
    for tag, fig in figures.items():
        save(fig, out / f"{tag}.png")
    replace_manifest(out, ["results.csv", "summary.md", *(f"{tag}.png" for tag in figures)])
    return summary


OUTPUTS_MANIFEST = "outputs.json"  # what the last comparison wrote into its --out


def replace_manifest(out: Path, written: list[str]) -> None:
    """Record what this comparison wrote, and remove what the previous one in the same folder
    wrote and this one did not (a plot of a scenario set no longer compared), so the folder
    holds one comparison; files it did not write are never touched."""
    manifest = out / OUTPUTS_MANIFEST
    loaded: object = []
    if manifest.is_file():
        with contextlib.suppress(ValueError, OSError):
            loaded = json.loads(manifest.read_text())
    # names of files in `out` only: a damaged or edited manifest deletes nothing elsewhere
    names = loaded if isinstance(loaded, list) else []
    previous = [n for n in names if isinstance(n, str) and Path(n).name == n]
    stale = [name for name in previous if name not in written and (out / name).is_file()]
    for name in stale:
        (out / name).unlink()
    if stale:
        print(f"removed {len(stale)} output(s) of the previous comparison in {out}: {', '.join(stale)}")
    write_file(manifest, json.dumps(written, indent=1))


def write_tensorboard(
    path: Path, rows: list[dict], specs: list[str], scenario_names: list[str],
    groups: dict[str, list[str]], figures: dict, summary: str,
) -> None:
    """Scalars per controller (mean and t-interval), per group (each training seed at its
    index, mean, IQM and bootstrap bounds), the figures and the summary as text."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(path))
    for name in scenario_names:
        for spec in specs:
            values = list(per_seed(rows, spec, name, HEADLINE).values())
            if values:
                mean, half = interval95(np.array(values))
                writer.add_scalar(f"compare/{name}/{spec}/{HEADLINE}", mean, 0)
                writer.add_scalar(f"compare/{name}/{spec}/{HEADLINE}_ci95", half, 0)
        for label, members in groups.items():
            s = group_summary(rows, members, name, HEADLINE)
            if s is None:
                continue
            for k, v in enumerate(s.per_seed):
                writer.add_scalar(f"compare/{name}/{label}/{HEADLINE}_per_seed", v, k)
            for key, v in (("mean", s.mean), ("mean_ci_low", s.mean_ci[0]), ("mean_ci_high", s.mean_ci[1]),
                           ("iqm", s.iqm), ("iqm_ci_low", s.iqm_ci[0]), ("iqm_ci_high", s.iqm_ci[1])):
                writer.add_scalar(f"compare/{name}/{label}/{HEADLINE}_{key}", v, 0)
    for tag, fig in figures.items():
        writer.add_figure(f"compare/{tag}", fig, 0, close=False)
    writer.add_text("compare/summary", summary, 0)
    writer.close()
