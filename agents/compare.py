"""`ankle compare`: every controller on the same scenario sets and seeds, side by side.

Work is split into units (one controller on a chunk of one scenario set's seeds) that run in
parallel processes; each unit builds the scenario's simulator, runs the controller for the
set's strides and returns one row per seed and stride. Outputs (see `write_outputs`):
results.csv, summary.md (mean and 95 % interval per controller, gap to the oracle),
trajectories.png and rmse.png, and optionally the same to TensorBoard.
"""

from __future__ import annotations

import csv
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats
from tqdm import tqdm

from agents.config import ProjectConfig
from agents.registry import make_controller
from agents.rollout import Trajectory
from agents.scenarios import ScenarioSet, run_scenario
from envs.metrics import METRIC_NAMES

RESULT_COLUMNS = ("controller", "scenario", "seed", "stride", *METRIC_NAMES)
HEADLINE = "rmse_10_55_deg"
# Oracle units are heavy (an optimisation per stride): they get one seed each.
CHUNK_SEEDS = {"oracle": 1}


@dataclass
class UnitResult:
    controller: str
    scenario: str
    rows: list[dict]
    example: Trajectory | None  # the first seed's run, for the trajectory plot
    restart_spread_deg: list[float]  # the oracle's: best minus worst restart, per ankle-stride


def run_unit(cfg: ProjectConfig, spec: str, scenario: ScenarioSet, seeds: list[int]) -> UnitResult:
    """One controller on some seeds of one scenario set (runs in a worker process)."""
    controller = make_controller(spec, cfg)
    runs = run_scenario(cfg, scenario, controller, seeds)
    rows = [
        {"controller": spec, "scenario": scenario.name, "seed": seed, "stride": k, **metrics}
        for seed, run in zip(seeds, runs)
        for k, metrics in enumerate(run.metrics)
    ]
    first = scenario.seed_list[0]
    report = getattr(controller, "report", None)
    spread = [v for per_ankle in report.restart_spread_deg for v in per_ankle] if report else []
    return UnitResult(spec, scenario.name, rows, runs[0] if seeds[0] == first else None, spread)


def plan_units(specs: list[str], scenarios: list[ScenarioSet]) -> list[tuple[str, ScenarioSet, list[int]]]:
    units = []
    for scenario in scenarios:
        seeds = scenario.seed_list
        for spec in specs:
            chunk = CHUNK_SEEDS.get(spec.partition(":")[0], len(seeds))
            units += [(spec, scenario, seeds[k : k + chunk]) for k in range(0, len(seeds), chunk)]
    return units


def compare(
    cfg: ProjectConfig,
    specs: list[str],
    scenarios: list[ScenarioSet],
    jobs: int = 2,
    progress: bool = True,
) -> tuple[list[dict], dict[str, dict[str, Trajectory]], dict[str, list[float]]]:
    """Rows of results.csv; per scenario, each controller's first-seed trajectory and the
    oracle's restart spreads (how far its optimiser may be from the optimum)."""
    for spec in specs:
        make_controller(spec, cfg)  # bad names fail now, before any work starts
    units = plan_units(specs, scenarios)
    results: list[UnitResult] = []
    bar = tqdm(total=len(units), desc="compare", unit="unit", disable=not progress)
    if jobs <= 1:
        for unit in units:
            results.append(run_unit(cfg, *unit))
            bar.update()
    else:
        # spawn, not fork: a forked child of a process that has run torch can deadlock
        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(run_unit, cfg, *unit) for unit in units]
            for future in futures:
                results.append(future.result())
                bar.update()
    bar.close()
    rows = [row for r in results for row in r.rows]
    examples: dict[str, dict[str, Trajectory]] = {}
    spreads: dict[str, list[float]] = {}
    for r in results:
        if r.example is not None:
            examples.setdefault(r.scenario, {})[r.controller] = r.example
        spreads.setdefault(r.scenario, []).extend(r.restart_spread_deg)
    return rows, examples, spreads


def interval95(values: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of its 95 % t-interval (0 for a single value)."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean())
    if values.size < 2:
        return mean, 0.0
    half = float(stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size))
    return mean, half


def per_seed(rows: list[dict], controller: str, scenario: str, metric: str) -> dict[int, float]:
    """Each seed's mean over its strides (the seeds are the independent samples)."""
    by_seed: dict[int, list[float]] = {}
    for r in rows:
        if r["controller"] == controller and r["scenario"] == scenario:
            by_seed.setdefault(int(r["seed"]), []).append(float(r[metric]))
    return {s: float(np.mean(v)) for s, v in sorted(by_seed.items())}


def summary_markdown(
    rows: list[dict],
    specs: list[str],
    scenario_names: list[str],
    spreads: dict[str, list[float]] | None = None,
) -> str:
    lines = [
        "# Controller comparison",
        "",
        "Mean over seeds (each seed averaged over its strides) with the 95 % t-interval. "
        "Gap to oracle: the paired difference in RMSE 10-55 % to the oracle on the same "
        "seeds; gap closed: the share of the feedforward schedule's gap (sensed phase if "
        "run, else the clock) that a controller closes.",
        "",
    ]
    baseline = "feedforward:sensed" if "feedforward:sensed" in specs else "feedforward"
    for name in scenario_names:
        oracle = per_seed(rows, "oracle", name, HEADLINE) if "oracle" in specs else {}
        lines += [
            f"## {name}",
            "",
            "| controller | seeds | RMSE 10-55 % [deg] | RMSE stance [deg] | end-stop hits "
            "| servo travel [deg] | gap to oracle [deg] | gap closed |",
            "|---|---|---|---|---|---|---|---|",
        ]
        base = per_seed(rows, baseline, name, HEADLINE)
        for spec in specs:
            head = per_seed(rows, spec, name, HEADLINE)
            if not head:
                continue
            cells = []
            for metric in (HEADLINE, "rmse_stance_deg", "end_stop_hits", "servo_travel_deg"):
                mean, half = interval95(np.array(list(per_seed(rows, spec, name, metric).values())))
                cells.append(f"{mean:.2f} ± {half:.2f}")
            gap, closed = "-", "-"
            if oracle and spec != "oracle":
                mean, half = interval95(np.array([head[s] - oracle[s] for s in head]))
                gap = f"{mean:.2f} ± {half:.2f}"
                if base and spec != baseline:
                    base_gap = np.mean([base[s] - oracle[s] for s in base])
                    closed = f"{100.0 * (1.0 - mean / base_gap):.0f} %" if base_gap > 0 else "-"
            lines.append(f"| {spec} | {len(head)} | " + " | ".join(cells) + f" | {gap} | {closed} |")
        spread = (spreads or {}).get(name)
        if spread:
            lines += [
                "",
                f"Oracle optimiser: over {len(spread)} ankle-strides its restarts' best RMSE "
                f"differ by {np.mean(spread):.3f} deg on average, {np.max(spread):.3f} deg at most.",
            ]
        lines.append("")
    return "\n".join(lines)


def write_results_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=RESULT_COLUMNS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def write_outputs(
    rows: list[dict],
    examples: dict[str, dict[str, Trajectory]],
    specs: list[str],
    scenario_names: list[str],  # ScenarioSet.name of each set, in order
    out: Path,
    tensorboard: Path | None = None,
    spreads: dict[str, list[float]] | None = None,
) -> str:
    """results.csv, summary.md, trajectories_SCENARIO.png, rmse.png (+ TensorBoard)."""
    from agents.plots import rmse_figure, save, trajectory_figure

    out.mkdir(parents=True, exist_ok=True)
    write_results_csv(rows, out / "results.csv")
    summary = summary_markdown(rows, specs, scenario_names, spreads)
    (out / "summary.md").write_text(summary)
    figures = {
        f"trajectories_{name}": trajectory_figure(examples[name], title=f"{name}: first seed, first stride")
        for name in scenario_names
        if name in examples
    }
    stats_by = {
        name: {
            spec: interval95(np.array(list(per_seed(rows, spec, name, HEADLINE).values()))) for spec in specs
        }
        for name in scenario_names
    }
    figures["rmse"] = rmse_figure(stats_by)
    if tensorboard is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(tensorboard))
        for name, by_spec in stats_by.items():
            for spec, (mean, half) in by_spec.items():
                writer.add_scalar(f"compare/{name}/{spec}/{HEADLINE}", mean, 0)
                writer.add_scalar(f"compare/{name}/{spec}/{HEADLINE}_ci95", half, 0)
        for tag, fig in figures.items():
            writer.add_figure(f"compare/{tag}", fig, 0, close=False)
        writer.add_text("compare/summary", summary, 0)
        writer.close()
    for tag, fig in figures.items():
        save(fig, out / f"{tag}.png")
    return summary
