"""Matplotlib figures (PNG, headless) of trajectories; the numbers sit beside them in files."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axis import Axis  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402

from agents.rollout import Trajectory  # noqa: E402

if TYPE_CHECKING:
    from envs.damper_fit import DamperFit
    from envs.gait_dataset import GaitDataset
    from sensing.sensing_config import FootSensingConfig


def _angle_and_valve_axes(ax_angle: plt.Axes, ax_valve: plt.Axes, xlabel: str, valve_label: str) -> None:
    """The labels, grid and valve range shared by the stride and the whole-walk figures."""
    ax_angle.set_ylabel("ankle angle [deg]\n(dorsiflexion +)")
    ax_angle.grid(alpha=0.3)
    ax_valve.set_ylabel(valve_label)
    ax_valve.set_xlabel(xlabel)
    ax_valve.set_ylim(-10, 280)
    ax_valve.grid(alpha=0.3)


def trajectory_figure(runs: dict[str, Trajectory], stride: int = 0, title: str = "") -> Figure:
    """Ankle angle of each run against the reference over one stride's gait cycle, with the
    damper setting beneath (the paper's Simulation 1 figure; Fig. 7 style for several runs)."""
    fig, (ax_angle, ax_damper) = plt.subplots(
        2, 1, figsize=(7, 5.5), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    reference_drawn = False
    for name, run in runs.items():
        sel = run.stride == stride
        pct = run.column("gait_pct")[sel]
        if not reference_drawn:
            ax_angle.plot(pct, run.column("theta_ref_deg")[sel], "k--", lw=1.6, label="reference")
            ax_angle.axvspan(10, 55, color="0.92", zorder=0, label="10-55 % (RMSE window)")
            reference_drawn = True
        ax_angle.plot(pct, run.column("theta_deg")[sel], lw=1.8, label=name)
        ax_damper.plot(pct, run.column("damper_deg")[sel], lw=1.4, label=name)
    ax_angle.legend(fontsize=8, loc="lower left")
    _angle_and_valve_axes(ax_angle, ax_damper, "gait cycle [%]", "damper angle [deg]")
    if title:
        ax_angle.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def walk_run_figure(runs: dict[str, Trajectory], title: str = "") -> Figure:
    """A whole walk as one figure: each run's ankle angle against the reference and its valve
    angle over time, the strides' modes as coloured bands behind both, and beside them each
    run's RMSE over its strides' mode windows, per mode."""
    from envs.walks import STRIDE_LABELS

    fig, (ax_angle, ax_valve) = plt.subplots(
        2, 1, figsize=(13, 5.5), sharex=True, gridspec_kw={"height_ratios": [2.0, 1]}
    )
    first = next(iter(runs.values()))
    t = first.column("time_s")
    colours = plt.get_cmap("tab10")
    drawn: set[int] = set()
    edges = np.flatnonzero(np.diff(first.label)) + 1
    for start, stop in zip(np.r_[0, edges], np.r_[edges, len(t)]):
        label = int(first.label[start])
        for ax in (ax_angle, ax_valve):
            ax.axvspan(t[start], t[stop - 1], color=colours(label % 10), alpha=0.13, lw=0,
                       label=STRIDE_LABELS[label] if ax is ax_angle and label not in drawn else None)
        drawn.add(label)
    ax_angle.plot(t, first.column("theta_ref_deg"), "k--", lw=1.0, label="reference")
    notes = []
    for name, run in runs.items():
        ax_angle.plot(run.column("time_s"), run.column("theta_deg"), lw=1.0, label=name)
        ax_valve.plot(run.column("time_s"), run.column("damper_deg"), lw=0.9, label=name)
        per_mode: dict[str, list[float]] = {}
        for m, label in zip(run.metrics, run.stride_labels()):
            per_mode.setdefault(STRIDE_LABELS[label], []).append(m["rmse_mode_deg"])
        notes.append(name + "\n" + "\n".join(f"  {k}: {np.nanmean(v):.2f}" for k, v in per_mode.items()))
    fig.text(0.835, 0.95, "RMSE over the mode\nwindow [deg]\n\n" + "\n\n".join(notes), fontsize=7,
             va="top", family="monospace")
    handles, names = ax_angle.get_legend_handles_labels()  # beneath the axes: no curve hidden
    fig.legend(handles, names, fontsize=7, loc="lower center", ncol=min(len(names), 8), frameon=False)
    _angle_and_valve_axes(ax_angle, ax_valve, "time [s]", "valve angle [deg]")
    if title:
        ax_angle.set_title(title.replace("\n", " "), fontsize=9)
    fig.tight_layout(rect=(0, 0.09, 0.83, 1))
    return fig


RMSE_CAPTION = (
    "Bars: mean RMSE 10-55 % over the scenario seeds; whiskers: 95 % t-interval over them. "
    "Policy groups: mean over training seeds, whiskers its 95 % t-interval over the seeds (these "
    "subjects fixed, so not comparable with the baselines' whiskers, which span subjects), "
    "dots each training seed."
)


def rmse_figure(bars_by_scenario: dict[str, dict[str, tuple[float, float, float, list[float]]]]) -> Figure:
    """RMSE 10-55 % per controller, one group of bars per scenario: (mean, interval low, interval
    high, dots) per bar; each value is written above its whisker, and a caption says what the
    bars and whiskers are."""
    scenarios = list(bars_by_scenario)
    controllers = list(dict.fromkeys(c for bars in bars_by_scenario.values() for c in bars))
    # the legend sits right of the axes: inside, it covered the value labels of the tallest bars
    fig, ax = plt.subplots(figsize=(min(16.0, max(6.0, 0.8 * len(controllers) * len(scenarios)) + 3.0), 4.6))
    width = 0.8 / len(controllers)
    top = 0.0
    for k, spec in enumerate(controllers):
        present = [j for j, s in enumerate(scenarios) if spec in bars_by_scenario[s]]
        x = np.array([j + (k - (len(controllers) - 1) / 2) * width for j in present])
        stats = [bars_by_scenario[scenarios[j]][spec] for j in present]
        means = np.array([m for m, *_ in stats])
        lows, highs = np.array([lo for _, lo, _, _ in stats]), np.array([hi for _, _, hi, _ in stats])
        bar = ax.bar(x, means, width, yerr=[means - lows, highs - means], capsize=3, label=spec)
        for xi, (_, _, _, dots) in zip(x, stats):
            if dots:
                ax.plot([xi] * len(dots), dots, "k.", ms=4, zorder=3)
        for xi, m, hi, (*_, dots) in zip(x, means, highs, stats):
            label_y = max([hi, *dots])
            ax.annotate(f"{m:.2f}", (xi, label_y), xytext=(0, 3), textcoords="offset points",
                        ha="center", va="bottom", fontsize=7, color=bar.patches[0].get_facecolor())
            top = max(top, label_y)
    ax.set_ylim(0, top * 1.15 + 1e-9)
    ax.set_xticks(range(len(scenarios)), scenarios)
    ax.set_ylabel("RMSE 10-55 % stance [deg]")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.3, axis="y")
    fig.text(0.01, 0.01, RMSE_CAPTION, fontsize=7, wrap=True, ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    return fig


def training_figure(evaluations: dict[str, list[float]], rewards: list[tuple[float, float]],
                    baseline: str, watched: dict[str, dict[str, list[float]]] | None = None) -> Figure:
    """Evaluation RMSE of the policy against the baseline over training steps (and on each
    watched set, thinner), and the mean episode reward beneath (from the run's TensorBoard
    events)."""
    fig, (ax_rmse, ax_reward) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    steps = evaluations["step"]
    ax_rmse.plot(steps, evaluations["policy_rmse_10_55_deg"], "o-", ms=3, label="policy")
    ax_rmse.plot(steps, evaluations["baseline_rmse_10_55_deg"], "--", label=baseline)
    for name, columns in (watched or {}).items():
        at = columns["step"]
        (line,) = ax_rmse.plot(at, columns["policy_rmse_10_55_deg"], lw=1, label=f"policy on {name}")
        ax_rmse.plot(at, columns["baseline_rmse_10_55_deg"], ":", lw=1, color=line.get_color(),
                     label=f"{baseline} on {name}")
    ax_rmse.set_ylabel("RMSE 10-55 % [deg]\n(evaluation seeds)")
    ax_rmse.legend(fontsize=8)
    ax_rmse.grid(alpha=0.3)
    if rewards:
        x, y = zip(*rewards)
        ax_reward.plot(x, y, lw=1.2)
    ax_reward.set_ylabel("mean episode reward")
    ax_reward.set_xlabel("environment steps")
    ax_reward.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def save(fig: Figure, path: Path) -> Path:
    """Write the figure as PNG atomically (a reader never sees half a file) and close it."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def plain_log_axis(axis: Axis) -> None:
    """Tick labels of a log axis as plain numbers (2, 5, 10, 20), not 1.2x10^1."""
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    two_and_five = FuncFormatter(lambda v, _: f"{v:g}" if f"{v:g}".lstrip("0.")[:1] in "25" else "")
    axis.set_minor_formatter(two_and_five)


def walk_figure(rmse_rezero_N: np.ndarray, rmse_fixed_N: np.ndarray, foot: FootSensingConfig) -> Figure:
    """Per-stride force RMSE over a long walk, re-zeroing in swing against the tare alone."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    strides = np.arange(1, len(rmse_rezero_N) + 1)
    ax.plot(strides, rmse_fixed_N, "-", color="tab:red", lw=1.0, label="tare only")
    ax.plot(strides, rmse_rezero_N, "-", color="tab:blue", lw=1.2, label="tare + re-zeroing in swing")
    m, lat = foot.magnetometer, foot.lattice
    ax.set_title(f"drift {m.drift_uT_per_s:g} uT/s, temperature +/-{m.temperature_swing_degC:g} degC "
                 f"over {m.temperature_period_s:g} s, creep {lat.creep_fraction:g}", fontsize=9)
    ax.set_xlabel("stride")
    ax.set_ylabel("force RMSE per stride [N] (rear and fore)")
    both = np.concatenate([rmse_rezero_N, rmse_fixed_N])
    both = both[np.isfinite(both) & (both > 0)]
    if both.size and both.max() >= 10 * both.min():  # a log axis where the two differ by decades
        ax.set_yscale("log")
        plain_log_axis(ax.yaxis)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # strides are whole: no tick at 2.5
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def damper_fit_figure(fit: DamperFit) -> Figure:
    """Per-angle damping coefficients and the fitted exponential (the paper's Fig. of eq. 9)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    phi = np.linspace(0.0, max(270.0, fit.angles_deg.max()), 200)
    ax.plot(fit.angles_deg, fit.damping_Ns_per_m, "o", label="measured b per angle")
    ax.plot(phi, fit.model(phi), "-", label=(
        f"{fit.fit_A_Ns_per_m:.2f} e^({fit.fit_k_per_deg:.4f} phi) + {fit.fit_c_Ns_per_m:.1f}, "
        f"R^2 = {fit.r_squared:.4f}"
    ))
    ax.set_xlabel("damper adjustment angle phi [deg]")
    ax.set_ylabel("damping coefficient b [N s/m]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def force_estimate_figure(
    time_s: np.ndarray, reference: np.ndarray, estimate: np.ndarray, figures: dict, unit: str
) -> Figure:
    """Estimated against reference force over time (the paper's Fig. 5b)."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(time_s, reference, "k-", lw=1.2, label="reference")
    ax.plot(time_s, estimate, "r-", lw=1.0, alpha=0.8, label="MLP estimate")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"force [{unit}]")
    ax.set_title(f"RMSE {figures['rmse']:.2f}, MAE {figures['mae']:.2f}, "
                 f"{figures['rmse_pct_full_scale']:.2f} % FS", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def event_error_figure(results: dict[str, dict[str, dict]]) -> Figure:
    """Gait-event timing per group: median |error| bars to the 95th percentile (whiskers) of
    each event without perturbation (top, numbers on the bars), and the heel strike's under
    every perturbation (bottom); the tables are in events.csv and summary.md."""
    from envs.sensed_events import EVENTS

    first = next(iter(results))
    groups = list(results[first])
    fig, axes = plt.subplots(2, 1, figsize=(max(7.0, 1.3 * len(groups) + 2), 7.5))
    x = np.arange(len(groups))

    def bars(ax: plt.Axes, series: dict[str, list[dict]], title: str) -> None:
        width = 0.8 / len(series)
        for k, (name, stats) in enumerate(series.items()):
            med = np.array([s["median_abs_ms"] for s in stats], dtype=float)
            p95 = np.array([s["p95_abs_ms"] for s in stats], dtype=float)
            pos = x - 0.4 + width * (k + 0.5)
            ax.bar(pos, med, width, label=name)
            ax.errorbar(pos, med, yerr=[np.zeros_like(med), np.nan_to_num(p95 - med)], fmt="none",
                        ecolor="0.3", capsize=2, lw=0.8)
            for xp, m, top in zip(pos, med, np.fmax(p95, med)):
                if np.isfinite(m):
                    ax.text(xp, top, f"{m:.0f}", ha="center", va="bottom", fontsize=6)
        ax.set_xticks(x, groups, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel("|timing error| [ms]\nbar: median, whisker: p95")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, ncol=4)
        ax.grid(axis="y", alpha=0.3)

    bars(axes[0], {e.replace("_", " "): [results[first][g][e] for g in groups] for e in EVENTS},
         f"gait events against the simulator's truth ({first})")
    bars(axes[1], {name: [r[g]["heel_strike"] if g in r else {"median_abs_ms": np.nan, "p95_abs_ms": np.nan}
                          for g in groups] for name, r in results.items()},
         "heel strike under each sensing perturbation")
    axes[1].axhline(20.0, color="k", lw=0.8, ls="--")
    axes[1].axhline(40.0, color="k", lw=0.8, ls=":")
    fig.tight_layout()
    return fig


def dataset_curves_figure(dataset: GaitDataset) -> Figure:
    """Each condition's angle, moment and vertical force over the cycle (SD bands where the
    dataset has them), its stride time, stance and peak moment written beside the curves."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    pct = np.arange(101)
    lines = []
    for name, c in dataset.curves.items():
        meta = dataset.meta.conditions[name]
        for ax, mean, sd in (
            (axes[0], c.angle_deg, c.angle_sd_deg),
            (axes[1], c.moment_Nm_per_kg, c.moment_sd_Nm_per_kg),
            (axes[2], c.grf_vertical_bw, c.grf_vertical_sd_bw),
        ):
            (line,) = ax.plot(pct, mean, label=name)
            ax.fill_between(pct, mean - sd, mean + sd, color=line.get_color(), alpha=0.2, linewidth=0)
            ax.axvline(c.stance_pct, color=line.get_color(), linestyle=":", linewidth=1)
        peak = int(np.argmax(c.moment_Nm_per_kg))
        lines.append(
            f"{name}: stride {c.stride_time_s:.3f} s, stance {c.stance_pct:.1f} %, peak moment "
            f"{c.moment_Nm_per_kg[peak]:.2f} N m/kg at {peak} %, "
            f"{meta.body_mass_kg or dataset.meta.body_mass_kg:g} kg"
        )
    for ax, label in zip(
        axes,
        (
            "ankle angle [deg], dorsiflexion +",
            "plantarflexor moment [N m/kg]",
            "vertical force [body weights]",
        ),
    ):
        ax.set_xlabel("gait cycle [%] (dotted: foot off)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{dataset.meta.name} ({dataset.meta.source})", fontsize=9)
    fig.text(0.01, 0.01, "\n".join(lines), fontsize=8, va="bottom")
    fig.tight_layout(rect=(0, 0.04 + 0.03 * len(lines), 1, 0.95))
    return fig
