"""`ankle sensing events`: the gait-event and phase benchmark (agents/event_runs.py) over a
scenario set's modes, under each sensing perturbation of configs/sensing_perturbations.yaml.

Every perturbation runs the same subjects and strides through the magnetometer simulator and
one set of force models (the project configuration's, trained without perturbations), so the
columns differ only by the perturbation. Results: events.csv (one row per perturbation, group
and event), summary.md (the same, as tables, with the command) and events.png.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from agents.atomic_dir import write_file
from agents.event_runs import AFTER_STANDING, AROUND, STANDING, STRIDES_AROUND, record_events, summarise
from agents.project_config import ProjectConfig
from agents.scenario_runs import ScenarioSet, scenario_batch
from configs import packaged
from configs.loader import load_tree
from configs.schema import ConfigError
from envs.force_sensing import resolve_force_model_dir
from envs.sensed_events import EVENTS
from envs.walks import STRIDE_LABELS
from sensing.sensing_config import FootSensingConfig

PERTURBATIONS = "sensing_perturbations.yaml"
COMMAND_DEG = 30.0  # the servo command the ankles walk under (forces do not depend on it)
TARGET_HS_MEDIAN_MS, TARGET_HS_P95_MS = 20.0, 40.0  # heel strike on level walking (issue 31)


def _merge(base: dict, patch: dict) -> dict:
    out = dict(base)
    for key, value in patch.items():
        nested = isinstance(value, dict) and isinstance(base.get(key), dict)
        out[key] = _merge(base[key], value) if nested else value
    return out


def perturbed_feet(base: FootSensingConfig, path: Path | None = None) -> dict[str, FootSensingConfig]:
    """Each named perturbation of the file (shipped by default) as a whole foot: its patch of
    `sensing.foot` over `base`; a bad patch is one line naming the perturbation."""
    path = path or packaged(PERTURBATIONS)
    tree = load_tree(path)
    if not isinstance(tree, dict) or not all(isinstance(v, dict) for v in tree.values()):
        raise ConfigError(f"{path}: expected a mapping of perturbation names to patches of sensing.foot")
    feet = {}
    for name, patch in tree.items():
        try:
            feet[name] = FootSensingConfig.model_validate(_merge(base.model_dump(), patch))
        except ValidationError as err:
            e = err.errors()[0]
            where = ".".join(str(p) for p in e["loc"])
            raise ConfigError(f"{path}: perturbation {name}: sensing.foot.{where}: {e['msg']}") from None
    return feet


def event_benchmark(
    cfg: ProjectConfig, scenarios: list[ScenarioSet], feet: dict[str, FootSensingConfig],
    seeds: list[int] | None, strides: int,
) -> dict[str, dict[str, dict[str, Any]]]:
    """{perturbation: {group: scores}} over the scenarios (each its own groups)."""
    base = cfg.model_copy(deep=True)
    base.env.observation.force_sensing = "magnetometer"
    base.env.observation.force_model_dir = resolve_force_model_dir(
        base.env.observation, base, base.sensing.foot.unperturbed(), base.sensing.force_model
    )
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for name, foot in feet.items():
        run = base.model_copy(deep=True)
        run.sensing.foot = foot
        records, labels = [], []
        for scenario in scenarios:
            batch = scenario_batch(run, scenario, seeds)
            walked = record_events(
                batch, strides, run.sensing.stance, run.controllers.phase_estimate, COMMAND_DEG
            )
            records += walked
            labels += [r.labels(scenario.condition or scenario.name) for r in walked]
        groups = summarise(records, labels, run.sensing.stance)
        results[name] = {g: groups[g] for g in sorted(groups, key=group_order)}
    return results


def group_order(group: str) -> tuple[int, str]:
    """Modes in the walks' order, then the transition groups, then anything else by name."""
    order = [*STRIDE_LABELS, AFTER_STANDING, AROUND]
    return (order.index(group), "") if group in order else (len(order), group)


CSV_FIELDS = [
    "perturbation", "group", "strides", "event", "median_abs_ms", "p95_abs_ms", "bias_ms", "n", "missed",
    "phase_median_abs_pct", "phase_p95_abs_pct", "stance_agreement_pct", "false_strikes", "seconds",
]


def csv_text(results: dict[str, dict[str, dict[str, Any]]]) -> str:
    """events.csv: one row per perturbation, group and event."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    for name, groups in results.items():
        for group, s in groups.items():
            for event in EVENTS:
                shared = {k: s[k] for k in CSV_FIELDS if k in s}
                w.writerow({"perturbation": name, "group": group, "event": event, **shared, **s[event]})
    return buf.getvalue()


def _fmt(v: float, digits: int = 1) -> str:
    return "-" if v != v else f"{v:.{digits}f}"


def level_verdict(groups: dict[str, dict[str, Any]], level: str) -> str:
    """The heel-strike target on level walking, met or missed, with the figures."""
    if level not in groups:
        return f"heel-strike target: no {level} strides in this run"
    hs = groups[level]["heel_strike"]
    met = hs["median_abs_ms"] <= TARGET_HS_MEDIAN_MS and hs["p95_abs_ms"] <= TARGET_HS_P95_MS
    return (
        f"heel strike on {level}: median |error| {_fmt(hs['median_abs_ms'])} ms (target <= "
        f"{TARGET_HS_MEDIAN_MS:g}), p95 {_fmt(hs['p95_abs_ms'])} ms (target <= {TARGET_HS_P95_MS:g}): "
        f"{'met' if met else 'MISSED'}"
    )


def summary_markdown(results: dict[str, dict[str, dict[str, Any]]], command: str, level: str) -> str:
    """summary.md: per perturbation, a table of every group's scores."""
    lines = [f"Command: `{command}`", ""]
    for name, groups in results.items():
        lines += [f"### Perturbation: {name}", "", level_verdict(groups, level), ""]
        lines += [
            "| group | strides | heel strike med / p95 (bias) ms | foot-flat | heel-off | toe-off | "
            "phase med / p95 % | stance agree % | false strikes |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for group, s in groups.items():
            cells = [
                f"{_fmt(s[e]['median_abs_ms'])} / {_fmt(s[e]['p95_abs_ms'])} ({_fmt(s[e]['bias_ms'])})"
                + (f", {s[e]['missed']} missed" if s[e]["missed"] else "")
                for e in EVENTS
            ]
            false = f"{s['false_strikes']}" + (f" in {s['seconds']:.0f} s" if group == STANDING else "")
            lines.append(
                f"| {group} | {s['strides']} | {' | '.join(cells)} | {_fmt(s['phase_median_abs_pct'], 2)} / "
                f"{_fmt(s['phase_p95_abs_pct'], 2)} | {_fmt(s['stance_agreement_pct'])} | {false} |"
            )
        lines.append("")
    lines.append(
        f"`{AROUND}`: the {STRIDES_AROUND} strides either side of each change of stride label; "
        f"`{AFTER_STANDING}`: the first stride after each standing segment."
    )
    return "\n".join(lines) + "\n"


def write_results(out: Path, results: dict[str, dict[str, dict[str, Any]]], command: str, level: str) -> None:
    """events.csv, summary.md and events.png in `out` (each replaced atomically)."""
    from agents.plots import event_error_figure, save

    out.mkdir(parents=True, exist_ok=True)
    write_file(out / "events.csv", csv_text(results))
    write_file(out / "summary.md", summary_markdown(results, command, level))
    save(event_error_figure(results), out / "events.png")
