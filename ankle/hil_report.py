"""The prototype in the loop against the pure simulation: `python -m ankle.hil_report`
(`make hil`) walks `ankle emulate --board simavr` under the unchanged `ankle deploy`, then
compares, on the same walk and seed, the ankle's RMSE over 10-55 % of each stride with
`ankle simulate` and the sensed forces with the truth, and times the chain from a frame's
conversion to the servo pulse that carries its command (docs/hardware-in-the-loop.md).

Every arm runs under one project configuration (`--config` and its `--set`s): the emulator
and the deployer get it on their command lines and `ankle simulate` loads the same, so the
three differ only in what they are meant to (the boards, the sensing, the host)."""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from agents.plots import save
from agents.project_config import DEFAULT_PROJECT_YAML, ProjectConfig, load_config
from ankle.simulate import simulate
from envs.metrics import EARLY_MID_STANCE_PCT
from hardware.review import force_error_by_stride, read_truth
from hardware.simavr_plant import CENTRE_US, SPAN_US
from hardware.walk_model import STEP_COLUMNS

SERVO_BAUD = 115_200
COMMAND_BYTES = 15  # a framed SERVO packet
UART_BITS_PER_BYTE = 10


def stride_rmse_10_55(steps: np.ndarray) -> np.ndarray:
    """RMSE (deg) of the ankle against its reference over 10-55 % of every whole stride of a
    plant's steps (.steps.csv rows), in stride order."""
    col = STEP_COLUMNS.index
    stride = steps[:, col("stride")].astype(int)
    lo, hi = EARLY_MID_STANCE_PCT
    out = []
    for k in range(0, stride.max()):  # the last stride may be cut short
        rows = steps[stride == k]
        window = (rows[:, col("gait_pct")] >= lo) & (rows[:, col("gait_pct")] <= hi)
        error = rows[window, col("ankle_deg")] - rows[window, col("theta_ref_deg")]
        out.append(float(np.sqrt(np.mean(error**2))))
    return np.array(out)


def chain_latency_s(chain: dict, travel_deg: float) -> dict[str, np.ndarray]:
    """Per servo pulse that carries a new command, the hops from the frame's conversion (rear
    m1's end) to the pulse's end: I2C, encoding and the streamer's UART (conversion -> the
    frame's last byte), the host (-> the command at the servo board), the servo UART, the
    wait for the next 20 ms servo frame, the pulse itself. A pulse carries the last command
    applied before it rose (the first command for its frame: one the deployer sends on its tick,
    without a new frame, names the last frame again); it is counted when its width is that
    command's."""
    frames = {int(seq): (t_end, t_conv) for t_end, seq, t_conv in chain["frames"]}
    commands = np.array(chain["commands"], dtype=float).reshape(-1, 3)
    uart_s = COMMAND_BYTES * UART_BITS_PER_BYTE / SERVO_BAUD
    # a command on the tick names the last frame again: only the first command for a frame counts
    _, first = np.unique(commands[:, 1], return_index=True)
    commands = commands[np.sort(first)]
    applied = commands[:, 0] + uart_s
    names = ("i2c_uart", "host", "servo_uart", "servo_frame", "pulse", "total")
    hops: dict[str, list[float]] = {k: [] for k in names}
    last = -1
    for rise, width in chain["pulses"]:
        k = int(np.searchsorted(applied, rise)) - 1
        if k < 0 or k == last:
            continue  # no command yet, or the same one as the last pulse
        _, seq, angle = commands[k]
        expected = CENTRE_US + SPAN_US * min(max(angle, -travel_deg / 2), travel_deg / 2) / travel_deg
        if int(seq) not in frames or abs(width - expected) > 0.01 * expected:
            continue
        last = k
        t_end, t_conv = frames[int(seq)]
        end = rise + width * 1e-6
        for name, value in (
            ("i2c_uart", t_end - t_conv), ("host", commands[k, 0] - t_end), ("servo_uart", uart_s),
            ("servo_frame", rise - applied[k]), ("pulse", width * 1e-6), ("total", end - t_conv),
        ):
            hops[name].append(value)
    return {k: np.array(v) for k, v in hops.items()}


def arm_arguments(config: Path, sets: list[str]) -> list[str]:
    """The project configuration every arm runs under, as `ankle emulate` and `ankle deploy`
    take it on their command lines (`arm_config` loads the same for `ankle simulate`)."""
    return ["--config", str(config), *(arg for text in sets for arg in ("--set", text))]


def arm_config(config: Path, sets: list[str], seed: int) -> ProjectConfig:
    """The configuration `ankle simulate` runs the comparison under: the walks' own."""
    return load_config(config, [*sets, f"seed={seed}"])


CLI = [sys.executable, "-m", "ankle.cli"]


def emulate_command(out: Path, board: str, duration_s: float, seed: int, arm: list[str]) -> list[str]:
    """`ankle emulate --board BOARD` for duration_s of walking after a 0.5 s rest, under `arm`
    (arm_arguments, then --hw-set ...); its truth in `out`, named after the board."""
    return [
        *CLI, "emulate", "--board", board, "--duration", str(duration_s + 0.5), "--rest-s", "0.5",
        "--clock-from-first-command", "--seed", str(seed), "--truth", str(out / f"{board}-truth.csv"), *arm,
    ]


def deploy_command(
    out: Path, board: str, duration_s: float, ports: dict[str, str], arm: list[str]
) -> list[str]:
    """`ankle deploy feedforward:sensed` on the ports the emulator printed, under the same `arm`."""
    return [
        *CLI, "deploy", "--controller", "feedforward:sensed", "--sensor-port", ports["sensor_port"],
        "--servo-port", ports["servo_port"], "--duration", str(duration_s + 5.0),
        "--log", str(out / f"{board}-deploy.csv"), "--quiet", *arm,
    ]


def run_walk(out: Path, board: str, duration_s: float, seed: int, arm: list[str]) -> dict[str, Path]:
    """The emulator and the deployer on one board; their files in `out` (named after the board)."""
    emulate = subprocess.Popen(
        emulate_command(out, board, duration_s, seed, arm), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True,
    )
    ports = json.loads(emulate.stdout.readline())
    deploy = subprocess.run(
        deploy_command(out, board, duration_s, ports, arm), capture_output=True, text=True,
        timeout=duration_s + 120,
    )
    _, emulate_err = emulate.communicate(timeout=60)
    (out / f"{board}-deploy.txt").write_text(deploy.stdout + deploy.stderr)
    (out / f"{board}-emulate.txt").write_text(emulate_err)
    truth = out / f"{board}-truth.csv"
    return {
        "truth": truth, "log": out / f"{board}-deploy.csv", "steps": truth.with_suffix(".steps.csv"),
        "chain": truth.with_suffix(".chain.json"),
    }


def force_rmse_N(files: dict[str, Path]) -> tuple[np.ndarray, int]:
    """The deployer's sensed forces against the truth over the walk (from the first loaded
    frame: before it, the foot rests untared): RMSE [rear, fore] N, and the frames."""
    m = force_error_by_stride(list(csv.DictReader(files["log"].open())), read_truth(files["truth"]))
    walking = np.cumsum(m["true_N"].sum(axis=1) > 0.0) > 0
    error = (m["estimate_N"] - m["true_N"])[walking]
    return np.sqrt(np.mean(error**2, axis=0)), len(error)


def report(runs: dict[str, dict[str, Path]], cfg: ProjectConfig, config_name: str, out: Path) -> list[str]:
    """The agreement and latency lines, and a figure (out/hil.png), for walks run under `cfg`
    (arm_config: `ankle simulate` runs under it too)."""
    import matplotlib.pyplot as plt

    seed = cfg.seed
    steps = {b: np.loadtxt(f["steps"], delimiter=",", skiprows=1, ndmin=2) for b, f in runs.items()}
    rmse = {b: stride_rmse_10_55(v) for b, v in steps.items()}
    n = min(len(v) for v in rmse.values())
    fil, emulated = rmse["simavr"][:n], rmse["python"][:n]
    simulated = np.array([m["rmse_10_55_deg"] for m in simulate(cfg, "feedforward:sensed", n).metrics])
    diff = fil - emulated
    forces = {b: force_rmse_N(f) for b, f in runs.items()}
    chain = json.loads(runs["simavr"]["chain"].read_text())
    hops = chain_latency_s(chain, cfg.servo.travel_deg)
    stalls = np.array(chain["stalls"], dtype=float).reshape(-1, 2)
    walk_stalls = stalls[stalls[:, 0] > chain["commands"][0][0], 1]
    lines = [
        f"{n} strides, seed {seed}, `ankle deploy feedforward:sensed`: RMSE 10-55 % with both firmwares in "
        f"simavr {fil.mean():.3f} deg, with the Python boards {emulated.mean():.3f} deg (difference "
        f"{diff.mean():+.3f}, per stride at most {np.abs(diff).max():.3f}); `ankle simulate` under the same "
        f"configuration ({config_name}; no deployer: the env's Gaussian force error, simulated time, no "
        f"safety guard's rate limit) "
        f"{simulated.mean():.3f} deg",
        *(
            f"sensed forces against the truth, {b} boards ({k} frames): RMSE rear {v[0]:.1f} N, "
            f"fore {v[1]:.1f} N"
            for b, (v, k) in forces.items()
        ),
        f"frame-to-pulse latency over {hops['total'].size} pulses (ms, p50 / p90 / max): "
        + "; ".join(
            f"{name} {1e3 * np.median(v):.2f} / {1e3 * np.percentile(v, 90):.2f} / {1e3 * v.max():.2f}"
            for name, v in hops.items() if v.size
        )
        + f"; the env's servo.latency_s {1e3 * cfg.servo.latency_s:.0f} ms",
        f"harness: {chain['harness']}",
        f"stalls during the walk (from the first command): {len(walk_stalls)}, "
        f"{walk_stalls.sum():.0f} ms in all, longest {walk_stalls.max(initial=0.0):.0f} ms",
    ]
    pure = emulated
    fig, (ax_rmse, ax_lat) = plt.subplots(1, 2, figsize=(11, 4))
    k = np.arange(len(fil))
    ax_rmse.plot(k, simulated, "^:", label=f"ankle simulate (mean {simulated.mean():.2f})")
    ax_rmse.plot(k, pure, "o-", label=f"deploy, Python boards (mean {pure.mean():.2f})")
    ax_rmse.plot(k, fil, "s--", label=f"deploy, firmware in simavr (mean {fil.mean():.2f})")
    ax_rmse.set(xlabel="stride", ylabel="RMSE 10-55 % [deg]", title="same walk, seed and configuration")
    top, bottom = max(fil.max(), pure.max(), simulated.max()), min(fil.min(), pure.min(), simulated.min())
    ax_rmse.set_ylim(top=top + 0.45 * (top - bottom))  # room for the legend above the strides
    ax_rmse.legend(loc="upper left", fontsize="small")
    names = [n for n in hops if n != "total" and hops[n].size]
    ax_lat.bar(names, [1e3 * np.median(hops[n]) for n in names])
    for i, n in enumerate(names):
        ax_lat.text(i, 1e3 * np.median(hops[n]), f"{1e3 * np.median(hops[n]):.1f}", ha="center", va="bottom")
    ax_lat.tick_params(axis="x", labelrotation=20)
    ax_lat.axhline(1e3 * cfg.servo.latency_s, color="k", ls=":", label="env servo.latency_s")
    ax_lat.set(ylabel="p50 [ms]", title=f"frame to pulse: p50 total {1e3 * np.median(hops['total']):.1f} ms")
    ax_lat.legend()
    fig.tight_layout()
    save(fig, out / "hil.png")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of walking")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--config", type=Path, default=Path(DEFAULT_PROJECT_YAML),
        help="project YAML of every arm: emulator, deployer and ankle simulate (default: %(default)s)",
    )
    parser.add_argument("--out", type=Path, default=None, help="folder for the run (default: a temp dir)")
    parser.add_argument(
        "--realtime-priority", type=int, default=0,
        help="SCHED_FIFO priority of both emulators and the deployer (the hardware YAML's "
        "realtime_priority): on a busy machine it keeps the boards in real time",
    )
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="ankle-hil-"))
    out.mkdir(parents=True, exist_ok=True)
    sets = ["sensing.force_model.epochs=50"]
    arm = [*arm_arguments(args.config, sets), "--hw-set", f"realtime_priority={args.realtime_priority}"]
    subprocess.run([*CLI, "emulate", "--make-force-models", *arm], check=True)
    runs = {board: run_walk(out, board, args.duration, args.seed, arm) for board in ("simavr", "python")}
    lines = report(runs, arm_config(args.config, sets, args.seed), str(args.config), out)
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines) + f"\nin {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
