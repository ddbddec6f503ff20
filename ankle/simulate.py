"""`ankle simulate`: run one controller over N strides and write trajectory, summary, plot."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from agents.plots import save, trajectory_figure
from agents.project_config import ProjectConfig
from agents.registry import make_controller
from agents.rollout import TRAJECTORY_COLUMNS, Trajectory, mean_metrics, run_strides
from configs.loader import dump_config
from envs.simulator import AnkleBatch


def simulate(cfg: ProjectConfig, controller_spec: str, n_strides: int) -> Trajectory:
    """One ankle under the configured conditions, seeded by `cfg.seed`."""
    if n_strides < 1:
        raise ValueError(f"--strides {n_strides}: must be at least 1")
    batch = AnkleBatch(cfg, n_envs=1)
    controller = make_controller(controller_spec, cfg)
    batch.reset(seeds=[cfg.seed])
    return run_strides(batch, controller, n_strides)[0]


def write_trajectory_csv(run: Trajectory, path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(TRAJECTORY_COLUMNS)
        for row in run.rows:
            writer.writerow(f"{v:.6g}" for v in row)


def write_outputs(
    cfg: ProjectConfig, controller_spec: str, run: Trajectory, out: Path
) -> dict[str, object]:
    """trajectory.csv, summary.json, trajectory.png (every stride, labelled) and config.yaml
    in `out`."""
    prepare_out_dir(out)
    write_trajectory_csv(run, out / "trajectory.csv")
    summary = {
        "controller": controller_spec,
        "strides": [{"stride": k, **m} for k, m in enumerate(run.metrics, start=1)],  # 1..N, as plotted
        "mean": mean_metrics(run.metrics),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    title = f"{controller_spec}: RMSE 10-55 % = {summary['mean']['rmse_10_55_deg']:.2f} deg"
    save(trajectory_figure(per_stride(controller_spec, run), title=title), out / "trajectory.png")
    dump_config(cfg, out / "config.yaml")
    return summary


def prepare_out_dir(out: Path) -> None:
    """Create the output directory; an existing file of that name is a usage error."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file; give a directory (created if missing)")
    out.mkdir(parents=True, exist_ok=True)


def per_stride(name: str, run: Trajectory) -> dict[str, Trajectory]:
    """Each stride of a run as its own labelled run (stride 1..N) for the trajectory plot."""
    strides = np.unique(run.stride)
    if strides.size == 1:
        return {name: run}
    views = {}
    for k, m in zip(strides, run.metrics):
        sel = run.stride == k
        views[f"{name}, stride {k + 1}"] = Trajectory(run.rows[sel], np.zeros(int(sel.sum()), dtype=int), [m])
    return views


def format_summary(summary: dict) -> str:
    lines = [f"controller: {summary['controller']}"]
    header = ["stride", "rmse_10_55_deg", "rmse_stance_deg", "peak_dorsiflexion_deg",
              "peak_dorsiflexion_pct", "end_stop_hits", "servo_travel_deg", "damper_energy_J"]
    lines.append("  ".join(f"{h:>10}" if i else h for i, h in enumerate(header)))
    for s in summary["strides"]:
        lines.append("  ".join(
            f"{s[h]:>{max(10, len(h))}.3g}" if i else f"{s[h]:>6d}" for i, h in enumerate(header)
        ))
    return "\n".join(lines)
