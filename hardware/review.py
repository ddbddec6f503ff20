"""`ankle review LOG`: a deploy log as plots (forces with stance, commands, loop timing) and
TensorBoard scalars, with the numbers printed beside them."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def _column(rows: list[dict], name: str) -> np.ndarray:
    return np.array([float(r[name]) if r[name] not in ("", None) else np.nan for r in rows])


def review(log: Path, out: Path, tensorboard: Path | None = None) -> str:
    from agents.plots import plt, save

    with Path(log).open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{log}: no cycles logged")
    t = _column(rows, "time_s")
    rear, fore = _column(rows, "force_rear_N"), _column(rows, "force_fore_N")
    command, requested = _column(rows, "command_deg"), _column(rows, "requested_deg")
    in_safe = _column(rows, "in_safe")
    events = [r["events"] for r in rows if r["events"]]
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, rear, label="rearfoot")
    axes[0].plot(t, fore, label="forefoot")
    axes[0].set_ylabel("estimated force [N]")
    axes[0].legend(fontsize=8)
    stances = [r["stance"] for r in rows]
    labels = sorted({s for s in stances if s})
    codes = np.array([labels.index(s) if s else np.nan for s in stances], dtype=float)
    axes[1].plot(t, codes, ".", ms=2)
    axes[1].set_yticks(range(len(labels)), labels, fontsize=7)
    axes[1].set_ylabel("stance")
    axes[2].plot(t, command, label="sent")
    axes[2].plot(t, requested, alpha=0.6, label="controller asked")
    axes[2].fill_between(
        t,
        np.nanmin(command),
        np.nanmax(command),
        where=in_safe > 0,
        color="r",
        alpha=0.15,
        label="safe setting",
    )
    axes[2].set_ylabel("servo [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, out / "deploy_review.png")
    dt = np.diff(t)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.hist(dt * 1e3, bins=60)
    ax.set_xlabel("cycle period [ms]")
    ax.set_ylabel("cycles")
    fig.tight_layout()
    save(fig, out / "loop_timing.png")
    if tensorboard is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(tensorboard))
        for k in range(0, len(rows), 1):
            for tag, series in (
                ("force_rear_N", rear),
                ("force_fore_N", fore),
                ("command_deg", command),
                ("in_safe", in_safe),
            ):
                if np.isfinite(series[k]):
                    writer.add_scalar(f"deploy/{tag}", series[k], k)
        writer.close()
    frames = np.isfinite(rear).sum()
    return "\n".join(
        [
            f"{len(rows)} cycles over {t[-1] - t[0]:.1f} s, {frames} with a sensor frame",
            f"cycle period p50 {1e3 * np.median(dt):.2f} ms, p99 {1e3 * np.percentile(dt, 99):.2f} ms",
            f"peak forces: rear {np.nanmax(rear):.0f} N, fore {np.nanmax(fore):.0f} N",
            f"cycles in the safe setting: {int(np.nansum(in_safe))}, safety events: {len(events)}",
            f"wrote {out}/deploy_review.png, loop_timing.png"
            + (f", TensorBoard in {tensorboard}" if tensorboard else ""),
        ]
    )
