"""`ankle sweep report`: what a study found. OUT/report.md (the best trials, parameter
importances, the best trial's bundle), optimization_history.png, intermediate_values.png,
parallel_coordinate.png, param_importances.png; with `--tensorboard DIR` every trial's
parameters and objective in TensorBoard's HParams view (one run per trial, its evaluations
as a curve).
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import optuna
from matplotlib.ticker import MaxNLocator
from optuna.trial import FrozenTrial, TrialState

from ankle.sweep import ATTR_SWEEP, retried_numbers, root_number, tally
from ankle.sweep_config import SweepConfig
from configs.schema import ConfigError

TOP = 10


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def ranked(study: optuna.Study) -> list[FrozenTrial]:
    """Complete trials, best first."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    sign = 1.0 if study.direction == optuna.study.StudyDirection.MINIMIZE else -1.0
    return sorted(done, key=lambda t: sign * t.value)


def importances(study: optuna.Study) -> dict[str, float]:
    """Optuna's parameter importances (PED-ANOVA) over the complete trials; {} when fewer
    than two trials are complete or no parameter varies."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    varying = [
        k for k in (done[0].params if done else {}) if len({json.dumps(t.params.get(k)) for t in done}) > 1
    ]
    if len(done) < 2 or not varying:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return optuna.importance.get_param_importances(study, params=varying)


def baseline_scores(study: optuna.Study) -> list[tuple[str, float]]:
    """What the runs' evaluation baseline scored on the evaluation set (from the runs), each
    distinct score once."""
    return sorted({
        (t.user_attrs["baseline"], round(t.user_attrs["baseline_rmse_10_55_deg"], 3))
        for t in study.get_trials(deepcopy=False)
        if "baseline_rmse_10_55_deg" in t.user_attrs
    })


def baseline_line(study: optuna.Study) -> str:
    parts = [f"`{name}` {value:.3f} deg" for name, value in baseline_scores(study)]
    return f"The runs' baseline on this set, RMSE 10-55 %: {', '.join(parts)}." if parts else ""


def report_table(study: optuna.Study, sweep: SweepConfig) -> str:
    metric = sweep.objective.metric
    best = ranked(study)
    keys = list(sweep.space)
    t = tally(study)
    lines = [
        f"# Sweep {study.study_name}",
        "",
        f"{sweep.description}".strip(),
        "",
        f"Objective: {metric} on `{sweep.objective.scenario}` ({sweep.objective.seeds} seeds), "
        f"{sweep.objective.reduce} over each run's evaluations, {study.direction.name.lower()}d.",
        f"Trials: {t.complete} complete, {t.pruned} pruned, {t.failed} failed, {t.running} running, "
        f"{t.waiting} queued; {t.retried} retried after a lost worker.",
        baseline_line(study),
        "",
        f"## Best trials (top {min(TOP, len(best))})",
        "",
        "| rank | trial | " + " | ".join(f"`{k}`" for k in keys) + f" | {metric} | worker | run directory |",
        "|" + "---|" * (len(keys) + 5),
    ]
    for rank, trial in enumerate(best[:TOP], 1):
        cells = [_cell(trial.params.get(k, "-")) for k in keys]
        lines.append(
            f"| {rank} | {trial.number} | " + " | ".join(cells) + f" | {trial.value:.4g} | "
            f"{trial.user_attrs.get('worker', '-')} | {trial.user_attrs.get('run_dir', '-')} |"
        )
    imp = importances(study)
    lines += ["", "## Parameter importances (PED-ANOVA over the complete trials)", ""]
    if imp:
        lines += ["| parameter | importance |", "|---|---|"]
        lines += [f"| `{k}` | {v:.3f} |" for k, v in imp.items()]
    else:
        lines.append("Needs at least two complete trials and a parameter that varies.")
    lines += ["", "## Best trial's policy bundle", ""]
    if best:
        lines.append(
            f"`{best[0].user_attrs.get('best_bundle', '-')}` (trial {best[0].number}, {best[0].value:.4g})"
        )
    else:
        lines.append("No trial is complete yet.")
    return "\n".join(lines) + "\n"


def objective_label(sweep: SweepConfig) -> str:
    """The objective in words and units, for the plots' axes (Optuna says "Objective Value")."""
    o = sweep.objective
    if o.metric == "gap_closed":
        return f"gap to the oracle closed on {o.scenario}\n(share of feedforward:sensed's; 1 = the oracle)"
    return f"RMSE 10-55 % on {o.scenario} [deg]\n({o.reduce} evaluation of each run)"


def baseline_levels(study: optuna.Study, sweep: SweepConfig) -> dict[str, float]:
    """Where the baseline sits on the objective's axis: its RMSE on the evaluation set (from
    the runs), or 0 for the gap closed (the baseline closes none of its own gap)."""
    if sweep.objective.metric == "gap_closed":
        return {"feedforward:sensed (0)": 0.0}
    return {f"{name} ({value:.2f} deg)": value for name, value in baseline_scores(study)}


def label_objective(fig: object, name: str, study: optuna.Study, sweep: SweepConfig) -> None:
    """Name the objective (metric, set, unit) where Optuna's plot says "Objective Value", and
    draw the baseline's level on the plots whose y axis is the objective."""
    label = objective_label(sweep)
    for ax in fig.axes:
        if ax.get_ylabel() == "Objective Value":
            ax.set_ylabel(label)
        if ax.get_ylabel() == "Intermediate Value":  # each run's evaluations over its training
            ax.set_ylabel(label.split("\n")[0] + "\n(each evaluation of each run)")
            ax.set_xlabel("environment steps")
        if "Objective Value" in ax.get_xlabel():  # the importances: "Importance for Objective Value"
            ax.set_xlabel(ax.get_xlabel().replace("Objective Value", sweep.objective.metric))
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        if "Objective Value" in ticks:  # the parallel coordinates' first axis
            named = [sweep.objective.metric if t == "Objective Value" else t for t in ticks]
            ax.set_xticks(ax.get_xticks(), named)
        for artist in [*ax.collections, *ax.lines]:
            if artist.get_label() == "Objective Value":  # the history's dots
                artist.set_label("each trial")
        if name in ("optimization_history", "intermediate_values") and "\n" in ax.get_ylabel():
            for text, level in baseline_levels(study, sweep).items():
                ax.axhline(level, color="k", ls="--", lw=1.0, label=f"baseline: {text}")
            if name == "optimization_history":
                ax.legend(fontsize=8)
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # trial numbers are whole
            else:  # one line per trial: a legend would list them all
                ax.text(0.01, 0.98, "dashed: baseline " + ", ".join(baseline_levels(study, sweep)),
                        transform=ax.transAxes, va="top", fontsize=8)


def write_plots(study: optuna.Study, out: Path, sweep: SweepConfig) -> list[Path]:
    """Optuna's matplotlib plots of the study as PNGs (those its trials allow), the objective
    named with its unit and the baseline drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    plots = {"optimization_history": lambda: ovm.plot_optimization_history(study)}
    if any(t.intermediate_values for t in study.get_trials(deepcopy=False)):
        # Every trial's evaluations over training steps: the pruned ones stop early.
        plots["intermediate_values"] = lambda: ovm.plot_intermediate_values(study)
    if done and done[0].params:
        plots["parallel_coordinate"] = lambda: ovm.plot_parallel_coordinate(study)
    if importances(study):
        plots["param_importances"] = lambda: ovm.plot_param_importances(
            study, params=list(importances(study))
        )
    written = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Optuna marks its matplotlib plots experimental
        for name, plot in plots.items():
            ax = plot()
            fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
            label_objective(fig, name, study, sweep)
            fig.set_size_inches(9, 5.5)
            fig.tight_layout()
            path = out / f"{name}.png"
            tmp = path.with_suffix(".tmp.png")
            fig.savefig(tmp, dpi=110)
            tmp.replace(path)
            plt.close(fig)
            written.append(path)
    return written


def _hparam(value: Any) -> bool | int | float | str:
    return value if isinstance(value, bool | int | float | str) else json.dumps(value)


def write_tensorboard(study: optuna.Study, logdir: Path) -> int:
    """One TensorBoard run per finished trial: its parameters and objective for the HParams
    view, its reported evaluations as the `sweep/objective` curve. Returns the run count."""
    from torch.utils.tensorboard import SummaryWriter

    retried = retried_numbers(study.get_trials(deepcopy=False))
    n = 0
    for trial in study.get_trials(deepcopy=False):
        if not trial.state.is_finished() or trial.number in retried:
            continue
        run = logdir / f"trial-{trial.number:04d}"
        with SummaryWriter(str(run)) as writer:
            for step, value in sorted(trial.intermediate_values.items()):
                writer.add_scalar("sweep/objective", value, step)
            params = {k: _hparam(v) for k, v in trial.params.items()}
            params.update(state=trial.state.name.lower(), queued_as=root_number(trial))
            value = trial.value if trial.value is not None else math.nan
            writer.add_hparams(params, {"sweep/value": value}, run_name=".")
        n += 1
    return n


def write_report(study: optuna.Study, out: Path, tensorboard: Path | None) -> str:
    if ATTR_SWEEP not in study.user_attrs:
        raise ConfigError(f"--study {study.study_name}: not an `ankle sweep` study (it holds no sweep)")
    sweep = SweepConfig.model_validate(study.user_attrs[ATTR_SWEEP])
    out.mkdir(parents=True, exist_ok=True)
    text = report_table(study, sweep)
    tmp = out / "report.md.tmp"
    tmp.write_text(text)
    tmp.replace(out / "report.md")
    plots = write_plots(study, out, sweep)
    tail = f"wrote {out}/report.md and " + ", ".join(p.name for p in plots)
    if tensorboard is not None:
        runs = write_tensorboard(study, tensorboard)
        tail += f"; {runs} trials in TensorBoard's HParams view: tensorboard --logdir {tensorboard}"
    return text + "\n" + tail
