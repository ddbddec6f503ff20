"""`ankle review LOG`: a deploy log as plots (forces with stance, commands, loop timing) and
TensorBoard scalars, with the numbers printed beside them; given the emulator's truth
(`ankle emulate --truth`), also the estimated forces against the true ones, stride by stride."""

from __future__ import annotations

import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from hardware.cycle_log import LOG_COLUMNS
from hardware.framed import SEQ_MODULUS, unwrap_seq
from sensing.stance import Stance
from sensing.tables import csv_dict_rows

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
# The numeric columns read (empty: no value that cycle), checked where the file and line are known.
PARSERS = {
    "time_s": float,
    "frame_time_ms": float,
    "frame_seq": int,
    "force_rear_N": float,
    "force_fore_N": float,
    "command_servo_deg": float,
    "requested_servo_deg": float,
    "in_safe": float,
}


def _check_row(log: Path, line: int, row: dict[str, str | None], header: list[str]) -> None:
    """A ValueError naming the file and line for a row cut short or with a number that is not one."""
    missing = [c for c in header if row[c] is None]
    if missing:
        listed = ", ".join(missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
        raise ValueError(
            f"{log}:{line}: {len(header) - len(missing)} cells, the header has {len(header)}: no {listed}"
        )
    for name, parse in PARSERS.items():
        cell = row.get(name)
        try:
            if cell:
                parse(cell)
        except ValueError:
            number = "an integer" if parse is int else "a number"
            raise ValueError(f"{log}:{line}: {cell!r} in column {name} is not {number}") from None


def read_log(log: Path) -> list[dict[str, str]]:
    """The rows of a deploy log; a ValueError (one line, with the file and line) if it is not one."""
    path = Path(log)
    if not path.is_file():
        raise ValueError(f"{log}: no such deploy log")
    with path.open(newline="") as f:
        reader = csv_dict_rows(path, f)
        header = list(reader.fieldnames or [])
        missing = [c for c in NEEDED if c not in header]
        if missing:
            raise ValueError(
                f"{log}: not a deploy log of this version: missing columns {', '.join(missing)} "
                f"(expected {len(LOG_COLUMNS)} columns from `ankle deploy --log`)"
            )
        rows = []
        for row in reader:
            _check_row(log, reader.line_num, row, header)
            rows.append(row)
    cycles = sum(map(is_cycle, rows))
    if cycles < 2:
        raise ValueError(f"{log}: {cycles} cycles logged; a review needs at least 2")
    return rows


def is_cycle(row: dict[str, str]) -> bool:
    """Whether a log row is a control cycle: the stop's row, last, has no cycle number."""
    return row["cycle"] != ""


def event_counts(rows: list[dict[str, str]]) -> Counter:
    """Safety and sensing events by kind ("rate limited", "watchdog", ...), each counted."""
    kinds: Counter = Counter()
    for r in rows:
        for event in filter(None, (r["events"] or "").split(";")):
            kinds[event.partition(":")[0].strip()] += 1
    return kinds


def _column(rows: list[dict], name: str) -> np.ndarray:
    """A numeric column of rows `read_log` checked; NaN where a cycle has no value."""
    return np.array([float(r[name]) if r[name] else np.nan for r in rows])


# stride_label: envs.walks.STRIDE_LABELS (-1 outside walks); truths written before it are read too
TRUTH_COLUMNS = ("seq", "t_sent_s", "force_rear_N", "force_fore_N", "ankle_deg", "stride_label")
STRIDES_COMPARED = 20  # the first and the last this many strides
TRUTH_CLOCK_TOLERANCE_MS = 50.0  # a frame's own time against when the emulator recorded it


def read_truth(path: Path) -> np.ndarray:
    """The emulator's truth CSV (`ankle emulate --truth`) as (frames, 6), a truth of before
    stride labels with -1 for them; a ValueError (one line) if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--truth {path}: no such file")
    with path.open() as f:
        header = f.readline().strip()
    legacy = header == ",".join(TRUTH_COLUMNS[:-1])
    if header != ",".join(TRUTH_COLUMNS) and not legacy:
        raise ValueError(f"--truth {path}: header {header[:80]!r}, expected {','.join(TRUTH_COLUMNS)}")
    try:
        truth = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"--truth {path}: {exc}") from None
    width = len(TRUTH_COLUMNS) - legacy
    if truth.shape[1] != width or not np.isfinite(truth).all():
        raise ValueError(f"--truth {path}: rows must hold {width} finite numbers")
    return np.column_stack([truth, np.full(len(truth), -1.0)]) if legacy else truth


def force_error_by_stride(rows: list[dict[str, str]], truth: np.ndarray) -> dict[str, np.ndarray]:
    """The logged force estimates against the truth of the frame each one read: per-cycle
    estimate and truth (n, 2) [rear, fore], and the stride each belongs to (0 before the first
    true heel strike; a stride starts where the true total force leaves zero). Frames are
    matched by sequence number (the log's 16-bit seqs unwrapped, their first lap found by the
    first frame's time stamp) and checked against each frame's own time stamp: a match sent
    more than TRUTH_CLOCK_TOLERANCE_MS from it is left out (the emulator was held up between
    stamping and sending), and when most matches are, the truth is another run's. Cycles
    without a frame or without an estimate (a failed cycle) are left out too."""
    read = [r for r in rows if r.get("frame_seq") and r["force_rear_N"] and r["force_fore_N"]]
    if read and not any(r.get("frame_time_ms") for r in read):
        raise ValueError(
            "--truth: the log's frames carry no board time (the AnySkin stream); it needs the framed protocol"
        )
    seq = unwrap_seq(np.array([int(r["frame_seq"]) for r in read], dtype=np.int64))
    truth_seq = truth[:, 0].astype(np.int64)
    if read:  # the laps the emulator had sent before the log's first frame: by its time stamp
        same = np.flatnonzero(truth_seq % SEQ_MODULUS == seq[0] % SEQ_MODULUS)
        first_ms = float(read[0]["frame_time_ms"] or "nan")
        if same.size and np.isfinite(first_ms):
            seq = seq + truth_seq[same[np.argmin(np.abs(1e3 * truth[same, 1] - first_ms))]] - seq[0]
    index_of = {int(q): k for k, q in enumerate(truth_seq)}
    pairs = [(r, index_of[int(q)]) for r, q in zip(read, seq) if int(q) in index_of]
    if len(pairs) < 2:
        raise ValueError("--truth: fewer than 2 logged frames are in the truth (another run's truth?)")
    lag_ms = np.array([float(r["frame_time_ms"]) - 1e3 * truth[i, 1] for r, i in pairs])
    on_time = np.abs(lag_ms) <= TRUTH_CLOCK_TOLERANCE_MS
    if on_time.mean() < 0.5:
        raise ValueError(
            f"--truth: {np.count_nonzero(~on_time)} of {len(pairs)} frames were sent more than "
            f"{TRUTH_CLOCK_TOLERANCE_MS:g} ms from their own time stamp (median "
            f"{np.median(lag_ms):.0f} ms): another run's truth"
        )
    pairs = [pair for pair, ok in zip(pairs, on_time) if ok]  # a frame stamped, then held up
    estimate = np.array([[float(r["force_rear_N"]), float(r["force_fore_N"])] for r, _ in pairs])
    true = truth[[i for _, i in pairs], 2:4]
    loaded = true.sum(axis=1) > 0.0
    strikes = np.flatnonzero(loaded[1:] & ~loaded[:-1]) + 1
    stride = np.searchsorted(strikes, np.arange(len(true)), side="right")
    return {"estimate_N": estimate, "true_N": true, "stride": stride}


def _rmse_N(error_N: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(error_N**2, axis=0))


def truth_lines(rows: list[dict[str, str]], truth_csv: Path, out: Path) -> list[str]:
    """Force RMSE against the emulator's truth, over the whole log and over the first and the
    last STRIDES_COMPARED whole strides, with a plot of the per-stride RMSE."""
    from agents.plots import plt, save

    m = force_error_by_stride(rows, read_truth(truth_csv))
    error, stride = m["estimate_N"] - m["true_N"], m["stride"]
    whole = np.arange(1, stride.max())  # strides with a start and an end in the log
    per_stride = np.array([_rmse_N(error[stride == s]) for s in whole]).reshape(-1, 2)
    overall = _rmse_N(error)
    lines = [
        f"forces against the truth ({len(error)} frames): RMSE rear {overall[0]:.1f} N, "
        f"fore {overall[1]:.1f} N (peaks {m['true_N'][:, 0].max():.0f} / {m['true_N'][:, 1].max():.0f} N)"
    ]
    if len(whole) >= 2 * STRIDES_COMPARED:
        first = _rmse_N(error[(stride >= 1) & (stride <= STRIDES_COMPARED)]).mean()
        last = _rmse_N(error[(stride > whole[-1] - STRIDES_COMPARED) & (stride <= whole[-1])]).mean()
        lines.append(
            f"{len(whole)} whole strides: mean module RMSE first {STRIDES_COMPARED} {first:.2f} N, "
            f"last {STRIDES_COMPARED} {last:.2f} N (ratio {last / first:.2f})"
        )
    else:
        lines.append(
            f"{len(whole)} whole strides: fewer than {2 * STRIDES_COMPARED}, "
            "so no comparison of the first strides with the last"
        )
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(whole, per_stride[:, 0], ".-", label="rearfoot")
    ax.plot(whole, per_stride[:, 1], ".-", label="forefoot")
    ax.set_xlabel("stride")
    ax.set_ylabel("force RMSE against the truth [N]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, out / "force_error_by_stride.png")
    lines.append(f"wrote {out}/force_error_by_stride.png")
    return lines


DETAIL_WINDOW_S = 5.0  # the stretch drawn in detail: five strides or so read, thirty overlap
OVERVIEW_BIN_S = 1.0


def _legend_outside(ax: object) -> None:
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def review_figure(
    t: np.ndarray, rear: np.ndarray, fore: np.ndarray, stance: list[str], command: np.ndarray,
    requested: np.ndarray, in_safe: np.ndarray,
) -> object:
    """Forces, stance and servo over the last DETAIL_WINDOW_S of the log, and beneath them the
    whole run at a glance: each second's peak forces and the cycles in the safe setting."""
    from agents.plots import plt

    start = max(t[0], t[-1] - DETAIL_WINDOW_S)
    near = t >= start
    fig, axes = plt.subplots(4, 1, figsize=(10, 8.5), gridspec_kw={"height_ratios": [1.2, 0.9, 1.2, 1.0]})
    detail = axes[:3]
    for ax in detail[1:]:
        ax.sharex(detail[0])
    detail[0].set_title(
        f"the last {t[-1] - start:.1f} s of {t[-1] - t[0]:.1f} s in detail; the whole run beneath", fontsize=9
    )
    detail[0].plot(t[near], rear[near], label="rearfoot")
    detail[0].plot(t[near], fore[near], label="forefoot")
    detail[0].set_ylabel("estimated force [N]")
    labels = [s.label for s in Stance]  # gait order, bottom to top
    codes = np.array([labels.index(s) if s in labels else np.nan for s in stance])
    detail[1].plot(t[near], codes[near], ".", ms=2)
    detail[1].set_yticks(range(len(labels)), labels, fontsize=7)
    detail[1].set_ylim(-0.5, len(labels) - 0.5)
    detail[1].set_ylabel("stance")
    detail[2].plot(t[near], command[near], label="sent")
    detail[2].plot(t[near], requested[near], alpha=0.6, label="controller asked")
    low, high = np.nanmin(command), np.nanmax(command)
    detail[2].fill_between(t[near], low, high, where=in_safe[near] > 0, color="r", alpha=0.15,
                           label="safe setting")
    detail[2].set_ylabel("servo [deg, -60..60]")
    detail[2].set_xlabel("time [s]")
    whole = axes[3]
    bins = np.floor((t - t[0]) / OVERVIEW_BIN_S).astype(int)
    edges = t[0] + OVERVIEW_BIN_S * np.arange(bins.max() + 1)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a second without frames: NaN, a gap
        for series, name in ((rear, "rearfoot"), (fore, "forefoot")):
            peaks = np.array([np.nanmax(series[bins == b]) for b in range(bins.max() + 1)])
            whole.plot(edges, peaks, ".-", ms=3, label=f"{name}: peak per {OVERVIEW_BIN_S:g} s")
    whole.fill_between(t, 0, 1, where=in_safe > 0, color="r", alpha=0.15, label="safe setting",
                       transform=whole.get_xaxis_transform())
    whole.axvspan(start, t[-1], color="0.85", zorder=0, label="drawn in detail above")
    whole.set_ylabel("peak force [N]")
    whole.set_xlabel("time [s] (the whole run)")
    for ax in axes:
        ax.grid(alpha=0.3)
    for ax in (detail[0], detail[2], whole):
        _legend_outside(ax)
    fig.tight_layout()
    return fig


def loop_timing_figure(dt_ms: np.ndarray, target_ms: float) -> object:
    """Histogram of the time between cycles over the range the bulk of them spans (up to
    twice the tick or the 99.9th percentile); longer gaps are counted in the legend, not drawn
    as a lone bar that squeezes the rest into one column."""
    from agents.plots import plt

    top = max(2.0 * target_ms, float(np.percentile(dt_ms, 99.9)))
    shown = dt_ms[dt_ms <= top]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.hist(shown, bins=60, range=(0.0, top))
    ax.axvline(target_ms, color="r", ls="--",
               label=f"target period {target_ms:g} ms (the tick: no frame this long, a cycle anyway)")
    p50, p99 = np.percentile(dt_ms, [50, 99])
    ax.plot([], [], " ", label=f"p50 {p50:.2f} ms, p99 {p99:.2f} ms, longest {dt_ms.max():.1f} ms")
    if shown.size < dt_ms.size:
        longer = dt_ms.size - shown.size
        ax.plot([], [], " ", label=f"{longer} gap{'s' * (longer > 1)} longer than {top:.1f} ms not drawn")
    ax.set_xlim(0.0, top)
    ax.set_xlabel("time between cycles [ms]")
    ax.set_ylabel("cycles")
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.02), borderaxespad=0.0)  # above the bars
    fig.tight_layout()
    return fig


def review(
    log: Path,
    out: Path,
    tensorboard: Path | None = None,
    loop_rate_hz: float = 100.0,
    truth_csv: Path | None = None,
) -> str:
    from agents.plots import save

    rows = read_log(log)
    t = _column(rows, "time_s")
    rear, fore = _column(rows, "force_rear_N"), _column(rows, "force_fore_N")
    command, requested = _column(rows, "command_servo_deg"), _column(rows, "requested_servo_deg")
    in_safe = np.where([is_cycle(r) for r in rows], _column(rows, "in_safe"), 0.0)
    events = event_counts(rows)
    out.mkdir(parents=True, exist_ok=True)
    save(review_figure(t, rear, fore, [r["stance"] for r in rows], command, requested, in_safe),
         out / "deploy_review.png")
    dt_ms = np.diff(t) * 1e3
    target_ms = 1e3 / loop_rate_hz
    save(loop_timing_figure(dt_ms, target_ms), out / "loop_timing.png")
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
            *(truth_lines(rows, truth_csv, out) if truth_csv is not None else []),
        ]
    )
