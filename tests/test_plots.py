"""What a reader of each plot sees, checked on the drawn figure: no legend over a value label,
no title cut off, whole strides on a stride axis, plain numbers on a log axis, a deploy review
that stays readable over a long run, a timing histogram not squeezed by one outlier. The
manual check beside these (docs/plots.md) says how each PNG was looked at."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from agents.plots import plt, rmse_figure, walk_figure


def _boxes(fig, artists) -> list:
    renderer = fig.canvas.get_renderer()
    return [a.get_window_extent(renderer) for a in artists]


def test_the_rmse_legend_covers_no_value_label():
    """Six controllers on two sets, the tallest bars' labels at the top left, where the legend
    used to sit."""
    names = ["feedforward", "feedforward:sensed", "rule-based", "fixed:135", "oracle", "policy:r/seed-*/best"]
    values = {"a": [12.1, 12.4, 5.15, 10.19, 2.47, 2.70], "held-out": [9.10, 9.65, 8.21, 12.68, 5.30, 6.08]}
    bars = {s: {n: (v, v - 0.8, v + 0.8, []) for n, v in zip(names, vs)} for s, vs in values.items()}
    fig = rmse_figure(bars)
    fig.canvas.draw()
    ax = fig.axes[0]
    (legend,) = _boxes(fig, [ax.get_legend()])
    labels = _boxes(fig, [t for t in ax.texts if t.get_text()[0].isdigit()])
    assert len(labels) == 12 and not any(legend.overlaps(b) for b in labels)
    plt.close(fig)


def test_the_render_frame_shows_its_whole_title():
    from envs.render import StrideView

    view = StrideView(270.0)
    for k in range(50):
        view.add(float(k), 0.1 * k, 0.0, 100.0)
    frame = view.frame("stride 12, t = 13.37 s")
    title = view.ax_angle.title.get_window_extent(view.canvas.get_renderer())
    height = frame.shape[0]
    assert title.y1 <= height and title.y0 >= 0  # inside the frame, not cut at its top
    view.close()


@pytest.mark.parametrize("strides, log", [(5, False), (200, True)])
def test_the_walk_plot_has_whole_strides_and_plain_numbers(strides, log):
    from sensing.sensing_config import FootSensingConfig

    k = np.arange(strides)
    fig = walk_figure(9 + 4 * np.sin(k), 12 + 1.5 * k, FootSensingConfig())
    fig.canvas.draw()
    ax = fig.axes[0]
    assert (ax.get_yscale() == "log") == log  # a log axis only where the curves span decades
    shown = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert all(float(t).is_integer() for t in shown)  # no stride 2.5
    labels = [t.get_text() for t in ax.get_yticklabels(minor=False) + ax.get_yticklabels(minor=True)]
    assert not any("times" in t or "^" in t for t in labels) and any(t for t in labels)
    plt.close(fig)


def synthetic_log(path, duration_s: float = 30.0) -> None:
    """A deploy log of a walk (1.07 s strides at 100 Hz) with one 70 ms stall."""
    t = np.arange(0.0, duration_s, 0.01) + np.random.default_rng(0).normal(0, 4e-4, int(duration_s * 100))
    t[len(t) // 2 :] += 0.06
    phase = (t % 1.07) / 1.07
    rear = np.where(phase < 0.35, 700 * np.sin(np.pi * np.clip(phase / 0.35, 0, 1)), 0.0)
    fore_phase = np.clip((phase - 0.2) / 0.42, 0, 1)
    fore = np.where((phase > 0.2) & (phase < 0.62), 800 * np.sin(np.pi * fore_phase), 0.0)
    command = np.where(phase < 0.1, -50.0, np.where(phase < 0.5, 30.0, -20.0))
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "cycle", "force_rear_N", "force_fore_N", "stance", "command_servo_deg",
                    "requested_servo_deg", "in_safe", "events"])
        for k in range(len(t)):
            stance = "no-contact" if rear[k] + fore[k] < 50 else "foot-flat"
            w.writerow([f"{t[k]:.4f}", k, f"{rear[k]:.1f}", f"{fore[k]:.1f}", stance, command[k], command[k],
                        int(t[k] < 0.5), ""])


def test_a_long_deploy_review_draws_a_few_strides_and_keeps_legends_off_the_data(tmp_path, monkeypatch):
    import agents.plots
    import hardware.review as review_module

    figures = {}  # the figures as drawn, not saved
    monkeypatch.setattr(agents.plots, "save", lambda fig, path: figures.setdefault(path.name, fig))
    synthetic_log(tmp_path / "log.csv")
    text = review_module.review(tmp_path / "log.csv", tmp_path / "out")
    fig = figures["deploy_review.png"]
    fig.canvas.draw()
    detail, whole = fig.axes[0], fig.axes[3]
    assert detail.get_xlim()[1] - detail.get_xlim()[0] <= 1.2 * review_module.DETAIL_WINDOW_S
    assert whole.get_xlim()[1] - whole.get_xlim()[0] >= 30.0  # and the whole run beneath
    for ax in (detail, fig.axes[2], whole):
        (legend,) = _boxes(fig, [ax.get_legend()])
        assert legend.x0 >= ax.get_window_extent().x1  # right of the data, not on it
    timing = figures["loop_timing.png"]
    ax = timing.axes[0]
    assert ax.get_xlim()[1] <= 25.0  # not 0-70 ms for one stall
    legend = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert "1 gap longer than 20.0 ms not drawn" in legend and "longest 70." in legend
    assert "p99" in text
    for f in figures.values():
        plt.close(f)


def test_the_whole_walk_plot_hides_no_curve_and_names_every_mode():
    from agents.plots import walk_run_figure
    from agents.project_config import ProjectConfig
    from agents.registry import make_controller
    from agents.scenario_runs import load_scenario, run_scenario

    cfg = ProjectConfig()
    scenario = load_scenario("walk-example")
    run = run_scenario(cfg, scenario, make_controller("feedforward", cfg), [0])[0]
    fig = walk_run_figure({"feedforward": run}, "walk-example")
    fig.canvas.draw()
    (legend,) = _boxes(fig, fig.legends)
    assert not any(legend.overlaps(box) for box in _boxes(fig, fig.axes))
    names = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {"level", "transition", "ramp_ascent", "stand", "stairs_descent", "reference"} <= names
    assert "stairs_descent:" in fig.texts[0].get_text()  # the per-mode RMSE beside the axes
    plt.close(fig)
