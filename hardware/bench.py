"""`ankle bench deploy`: frame-in to command-out latency through real pseudo-terminals.

The emulator stamps each sensor frame when it leaves and each servo command when it comes
back; a command names the sensor frame it answers, so latency = command received - frame sent,
measured on one clock, and includes both serial hops, parsing, sensing, control and safety.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from agents.config import ProjectConfig
from hardware.cli import build_deployer
from hardware.config import HardwareConfig
from hardware.deploy import Deployer, DeploySummary
from hardware.emulator import spawn_emulator


def deploy_on_emulator(
    cfg: ProjectConfig, controller: str, seconds: float, work: Path, emulator_args: list[str] | None = None
) -> tuple[DeploySummary, Deployer, dict]:
    """Deploy `controller` for `seconds` against an emulator process (which runs 3 s longer,
    writing into `work`); returns the summary, the deployer and the emulator's link names."""
    emulator, ports = spawn_emulator(seconds + 3, work, emulator_args)
    deployer = build_deployer(
        cfg,
        HardwareConfig(),
        controller,
        ports["sensor_port"],
        ports["servo_port"],
        work / "log.csv",
        dry_run=False,
        live=False,
    )
    summary = deployer.run(seconds)
    emulator.wait(timeout=seconds + 30)
    return summary, deployer, ports


def bench_deploy(cfg: ProjectConfig, seconds: float = 6.0, controller: str = "feedforward:sensed") -> str:
    work = Path(tempfile.mkdtemp(prefix="ankle-bench-deploy-"))
    truth = work / "truth.csv"
    summary, _, _ = deploy_on_emulator(cfg, controller, seconds, work, ["--truth", str(truth)])
    sent = {int(row[0]): row[1] for row in np.loadtxt(truth, delimiter=",", skiprows=1, ndmin=2)}
    commands = np.loadtxt(truth.with_suffix(".commands.csv"), delimiter=",", skiprows=1, ndmin=2)
    latency_ms, answered = [], set()
    for t_received, _, seq in commands:
        if int(seq) in sent and int(seq) not in answered:  # the first command after a frame
            answered.add(int(seq))
            latency_ms.append(1e3 * (t_received - sent[int(seq)]))
    lat = np.array(latency_ms)
    p50, p99 = np.percentile(lat, [50, 99])
    loop = summary.loop
    return "\n".join(
        [
            f"frame-in to command-out latency over {len(lat)} frames ({controller}, 100 Hz loop, ptys):",
            f"  p50 {p50:.2f} ms   p99 {p99:.2f} ms   max {lat.max():.2f} ms",
            "  (a frame waits for the next loop cycle, so up to one 10 ms period is scheduling)",
            f"loop: on time {100 * loop['on_time_fraction']:.2f} %, work p50 {loop['work_p50_ms']:.2f} ms "
            f"p99 {loop['work_p99_ms']:.2f} ms",
        ]
    )
