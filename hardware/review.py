"""`ankle review LOG`: a deploy log as plots (forces with stance, commands, loop timing) and
TensorBoard scalars, with the numbers printed beside them."""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import numpy as np

from hardware.deploy import LOG_COLUMNS
from sensing.stance import Stance

NEEDED = (
    "time_s",
    "force_rear_N",
    "force_fore_N",
    "stance",
    "command_servo_deg",
    "requested_servo_deg",
    "in_safe",
    "events",
)


def read_log(log: Path) -> list[dict[str, str]]:
    """The rows of a deploy log; a ValueError (one line) if it is not one."""
    path = Path(log)
    if not path.is_file():
        raise ValueError(f"{log}: no such deploy log")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in NEEDED if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(
                f"{log}: not a deploy log of this version: missing columns {', '.join(missing)} "
                f"(expected {len(LOG_COLUMNS)} columns from `ankle deploy --log`)"
            )
        rows = list(reader)
    if len(rows) < 2:
        raise ValueError(f"{log}: {len(rows)} cycles logged; a review needs at least 2")
    return rows


def event_counts(rows: list[dict[str, str]]) -> Counter:
    """Safety and sensing events by kind ("rate limited", "watchdog", ...), each counted."""
    kinds: Counter = Counter()
    for r in rows:
        for event in filter(None, (r["events"] or "").split(";")):
            kinds[event.partition(":")[0].strip()] += 1
    return kinds


def _column(rows: list[dict], name: str) -> np.ndarray:
    try:
        return np.array([float(r[name]) if r[name] not in ("", None) else np.nan for r in rows])
    except ValueError as exc:
        raise ValueError(f"column {name}: {exc}") from None


def review(log: Path, out: Path, tensorboard: Path | None = None, loop_rate_hz: float = 100.0) -> str:
    from agents.plots import plt, save

    rows = read_log(log)
    t = _column(rows, "time_s")
    rear, fore = _column(rows, "force_rear_N"), _column(rows, "force_fore_N")
    command, requested = _column(rows, "command_servo_deg"), _column(rows, "requested_servo_deg")
    in_safe = _column(rows, "in_safe")
    events = event_counts(rows)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, rear, label="rearfoot")
    axes[0].plot(t, fore, label="forefoot")
    axes[0].set_ylabel("estimated force [N]")
    axes[0].legend(fontsize=8)
    labels = [s.label for s in Stance]  # gait order, bottom to top
    codes = np.array([labels.index(r["stance"]) if r["stance"] in labels else np.nan for r in rows])
    axes[1].plot(t, codes, ".", ms=2)
    axes[1].set_yticks(range(len(labels)), labels, fontsize=7)
    axes[1].set_ylim(-0.5, len(labels) - 0.5)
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
    axes[2].set_ylabel("servo [deg, -60..60]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, out / "deploy_review.png")
    dt_ms = np.diff(t) * 1e3
    target_ms = 1e3 / loop_rate_hz
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.hist(dt_ms, bins=60)
    ax.axvline(
        target_ms,
        color="r",
        ls="--",
        label=f"target period {target_ms:g} ms (the tick: no frame this long, a cycle anyway)",
    )
    ax.set_xlabel("time between cycles [ms]")
    ax.set_ylabel("cycles")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, out / "loop_timing.png")
    if tensorboard is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(tensorboard))
        for k in range(len(rows)):
            for tag, series in (
                ("force_rear_N", rear),
                ("force_fore_N", fore),
                ("command_servo_deg", command),
                ("in_safe", in_safe),
            ):
                if np.isfinite(series[k]):
                    writer.add_scalar(f"deploy/{tag}", series[k], k)
        writer.close()
    frames = int(np.isfinite(rear).sum())
    kinds = ", ".join(f"{kind} {n}" for kind, n in sorted(events.items())) or "none"
    return "\n".join(
        [
            f"{len(rows)} cycles over {t[-1] - t[0]:.1f} s, {frames} with a sensor frame",
            f"time between cycles p50 {np.median(dt_ms):.2f} ms, p99 {np.percentile(dt_ms, 99):.2f} ms "
            f"(tick {target_ms:g} ms)",
            f"peak forces: rear {np.nanmax(rear):.0f} N, fore {np.nanmax(fore):.0f} N",
            f"cycles in the safe setting: {int(np.nansum(in_safe))}; events: {kinds}",
            f"wrote {out}/deploy_review.png, loop_timing.png"
            + (f", TensorBoard in {tensorboard}" if tensorboard else ""),
        ]
    )
