"""`ankle bench deploy`: frame-in to command-out latency through real pseudo-terminals.

The emulator (its own process) stamps each sensor frame just before its write (after the
model step and stride synthesis that produce it) and each servo command as its select wakes
for it; a command names the sensor frame it answers, so latency = command received - frame
sent, measured on one clock, and includes both serial hops (each through the kernel's pty
worker), parsing, sensing, control and safety. Every frame sent while the deployer runs counts:
one that a newer frame overtook in the same read is answered by the newer frame's command.
Run with sensor frames at 100 Hz and at 1 kHz: the deployer runs a cycle per fresh frame, so
neither waits for a tick. docs/hardware-latency.md says where the time goes.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from agents.project_config import ProjectConfig
from hardware.deploy import Deployer, DeploySummary, open_deployer
from hardware.emulator import spawn_emulator
from hardware.force_models import make_simulated_force_models
from hardware.framed import unwrap_seq
from hardware.hardware_config import HardwareConfig

FRAME_RATES_HZ = (100.0, 1000.0)
# (heading, hardware.yaml realtime_priority, cpu_wakeup_latency_us): the deployer's request
# holds for the whole machine, the emulator's process included
SETTINGS: tuple[tuple[str, int, int | None], ...] = (
    ("normal scheduler", 0, None),
    ("normal scheduler, idle CPUs polling (cpu_wakeup_latency_us 0)", 0, 0),
    ("SCHED_FIFO priority 10 (both processes), idle CPUs polling", 10, 0),
)


def deploy_on_emulator(
    cfg: ProjectConfig,
    controller: str,
    seconds: float,
    work: Path,
    emulator_args: list[str] | None = None,
    hw: HardwareConfig | None = None,
    tare_s: float = 0.0,
) -> tuple[DeploySummary, Deployer, dict]:
    """Deploy `controller` for `seconds` (after a tare of `tare_s`) against an emulator process
    (writing into `work`), whose fault windows and run (1 s longer than both) count from the
    deployer's first command; returns the summary, the deployer and the emulator's link names."""
    emulator, ports = spawn_emulator(
        seconds + tare_s + 1, work, ["--clock-from-first-command", *(emulator_args or [])]
    )
    try:
        with open_deployer(
            cfg,
            hw or HardwareConfig(),
            controller,
            ports["sensor_port"],
            ports["servo_port"],
            work / "log.csv",
            tare_s=tare_s,
        ) as deployer:
            summary = deployer.run(seconds)
    finally:
        emulator.wait(timeout=seconds + 90)
    return summary, deployer, ports


def latencies_ms(truth_csv: Path) -> tuple[np.ndarray, int]:
    """Per sensor frame sent while the deployer answered: frame sent -> first command back that
    answers it or a later frame (ms), and how many of those frames no command named (two came
    in one read and the cycle acted on the newer: the older is answered by that command, so
    the tail counts a frame that waited, rather than leaving it out)."""
    truth = np.loadtxt(truth_csv, delimiter=",", skiprows=1, ndmin=2)
    commands = np.loadtxt(Path(truth_csv).with_suffix(".commands.csv"), delimiter=",", skiprows=1, ndmin=2)
    if not len(commands):
        return np.zeros(0), 0
    received_s, named = commands[:, 0], commands[:, 2].astype(np.int64)
    answered = np.maximum.accumulate(unwrap_seq(named))  # highest seq answered so far
    seq, sent_s = truth[:, 0].astype(np.int64), truth[:, 1]
    first = np.searchsorted(answered, seq, side="left")  # the first command covering each frame
    # frames sent after the first command came back (the deployer is running) and answered
    keep = (sent_s >= received_s[0]) & (first < len(answered))
    first = first[keep]
    superseded = int(np.count_nonzero(answered[first] != seq[keep]))
    return 1e3 * (received_s[first] - sent_s[keep]), superseded


def bench_deploy(cfg: ProjectConfig, seconds: float = 6.0, controller: str = "feedforward:sensed") -> str:
    make_simulated_force_models(cfg)  # the bench prepares what the deploy looks up (once; cached)
    lines = [
        f"frame-in to command-out latency through two pseudo-terminals ({controller}, {seconds:g} s each):"
    ]
    for heading, priority, wakeup_us in SETTINGS:
        lines.append(f"  {heading}:")
        hw = HardwareConfig(realtime_priority=priority, cpu_wakeup_latency_us=wakeup_us)
        for rate_hz in FRAME_RATES_HZ:
            load = os.getloadavg()[0]  # the figures depend on what else runs: said beside them
            with tempfile.TemporaryDirectory(prefix="ankle-bench-deploy-") as tmp:
                lines += _bench_case(cfg, controller, seconds, hw, rate_hz, Path(tmp), load)
    lines.append(policy_inference_line())
    return "\n".join(lines)


def _bench_case(
    cfg: ProjectConfig,
    controller: str,
    seconds: float,
    hw: HardwareConfig,
    rate_hz: float,
    work: Path,
    load: float,
) -> list[str]:
    """One deploy against the emulator at `rate_hz` with `hw`'s scheduling: its report lines."""
    truth = work / "truth.csv"
    args = [
        "--truth",
        str(truth),
        "--frame-rate-hz",
        str(rate_hz),
        "--hw-set",
        f"realtime_priority={hw.realtime_priority}",
    ]
    summary, _, _ = deploy_on_emulator(cfg, controller, seconds, work, args, hw)
    lat, superseded = latencies_ms(truth)
    p50, p99 = np.percentile(lat, [50, 99])
    loop = summary.loop
    return [
        f"    sensor frames at {rate_hz:g} Hz: p50 {p50:.3f} ms   p99 {p99:.3f} ms"
        f"   max {lat.max():.2f} ms over {len(lat)} frames"
        f" ({superseded} answered by a newer frame's command); load average {load:.2f}",
        f"      loop: {loop['cycles']} cycles ({loop['frame_cycles']} on a frame), missed ticks "
        f"{loop['misses']}, cycle work p50 {loop['work_p50_ms']:.3f} ms p99 {loop['work_p99_ms']:.3f} ms",
        f"      in the deployer, frame read to command written: p50 {loop['response_p50_ms']:.3f} ms "
        f"p99 {loop['response_p99_ms']:.3f} ms",
    ]


def policy_inference_line(train_yaml: str = "train/headline.yaml") -> str:
    """Single-frame cost of a policy on this host, of the headline run's architecture and
    observation. The weights are a fresh initialisation: the cost does not depend on them."""
    from agents.policy import PolicyController, inference_microseconds
    from agents.train_config import load_train_config
    from agents.training import build_model, make_training_env, project_config
    from configs import find_config

    tcfg = load_train_config(find_config(train_yaml))
    cfg = project_config(tcfg)
    with tempfile.TemporaryDirectory(prefix="ankle-bench-policy-") as work:
        model = build_model(tcfg, make_training_env(cfg, tcfg), Path(work))
        controller = PolicyController.from_model(model, None, cfg, tcfg.algorithm)
        t = inference_microseconds(controller)
    return (
        f"policy inference, one frame ({tcfg.algorithm}, net_arch {tcfg.policy_kwargs.get('net_arch')}, "
        f"{len(controller.observation_names)} observations): numpy actor {t['actor_us']:.1f} us, "
        f"whole act {t['act_us']:.1f} us (no torch; timeit best of 7 x 2000)"
    )
