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


def baseline_line(study: optuna.Study) -> str:
    """What the runs' evaluation baseline scored on the evaluation set (from the runs)."""
    scored = {
        (t.user_attrs["baseline"], round(t.user_attrs["baseline_rmse_10_55_deg"], 3))
        for t in study.get_trials(deepcopy=False)
        if "baseline_rmse_10_55_deg" in t.user_attrs
    }
    parts = [f"`{name}` {value:.3f} deg" for name, value in sorted(scored)]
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


def write_plots(study: optuna.Study, out: Path) -> list[Path]:
    """Optuna's matplotlib plots of the study as PNGs (those its trials allow)."""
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
    plots = write_plots(study, out)
    tail = f"wrote {out}/report.md and " + ", ".join(p.name for p in plots)
    if tensorboard is not None:
        runs = write_tensorboard(study, tensorboard)
        tail += f"; {runs} trials in TensorBoard's HParams view: tensorboard --logdir {tensorboard}"
    return text + "\n" + tail
