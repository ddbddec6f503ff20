"""`ankle deploy`: a controller on the prototype, through the same sensing stack as simulation.

Each cycle of the fixed-rate loop: read the sensor link -> latest valid frame -> the sensing
pipeline (force MLPs, stance classifier, channel health) -> the controller (a policy bundle
builds its observation with the environment's own `ObservationBuilder`) -> the safety layer ->
the servo link, then one log row. Anything that raises in a cycle sends the safe setting; on
exit (duration, Ctrl-C, SIGTERM) the safe setting is sent and the log flushed and closed.
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.config import ProjectConfig
from agents.controllers import Controller, ControllerInput
from envs.damper import Damper
from hardware.config import HardwareConfig
from hardware.framed import FramedReader, PacketType, encode, servo_payload
from hardware.link import SerialLink
from hardware.loop import FixedRateLoop, LoopStats
from hardware.safety import SafetyGuard
from hardware.sensor_stream import SensorStream, channels_of
from sensing.magnetometer import CHANNEL_NAMES
from sensing.pipeline import SensingPipeline

RAW_COLUMNS = tuple(f"{module}_{c}" for module in ("rear", "fore") for c in CHANNEL_NAMES)
LOG_COLUMNS = (
    "time_s",
    "cycle",
    "frame_time_ms",
    "frame_seq",
    *RAW_COLUMNS,
    "force_rear_N",
    "force_fore_N",
    "stance",
    "ankle_deg",
    "ankle_vel_deg_s",
    "observation",
    "requested_deg",
    "command_deg",
    "sent",
    "in_safe",
    "events",
)


class CycleLog:
    """Every cycle as a CSV row; flushed every `flush_every` rows so that a crash loses at
    most those rows, and fsynced on close."""

    def __init__(self, path: Path, flush_every: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = self.path.open("w", newline="")
        self.writer = csv.writer(self.file)
        self.writer.writerow(LOG_COLUMNS)
        self.flush_every = flush_every
        self.rows = 0

    def write(self, row: list) -> None:
        self.writer.writerow(row)
        self.rows += 1
        if self.rows % self.flush_every == 0:
            self.file.flush()

    def close(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()


@dataclass
class DeploySummary:
    loop: dict[str, float]
    frames: int
    drops: dict[str, int]
    safety: dict[str, int]
    acks: int
    stop_reason: str

    def text(self) -> str:
        loop = self.loop
        return "\n".join(
            [
                f"stopped: {self.stop_reason}",
                f"cycles {loop['cycles']}, on time {100 * loop['on_time_fraction']:.2f} %, overruns "
                f"{loop['overruns']}, work p50 {loop['work_p50_ms']:.2f} ms p99 {loop['work_p99_ms']:.2f} ms",
                f"sensor frames {self.frames}, drops {self.drops}",
                f"safety {self.safety}, servo acks {self.acks}",
            ]
        )


class Deployer:
    def __init__(
        self,
        cfg: ProjectConfig,
        hw: HardwareConfig,
        controller: Controller,
        pipeline: SensingPipeline,
        sensor_link: SerialLink,
        servo_link: SerialLink,
        log_path: Path,
        dry_run: bool = False,
        live: bool = False,
    ) -> None:
        self.cfg, self.hw, self.controller, self.pipeline = cfg, hw, controller, pipeline
        self.sensors = SensorStream(sensor_link, hw.sensor)
        self.servo_link = servo_link
        self.acks = FramedReader()
        self.log = CycleLog(log_path, hw.log_flush_every)
        self.dry_run, self.live = dry_run, live
        damper = Damper(cfg.damper, cfg.servo)
        self.period_s = 1.0 / hw.loop_rate_hz
        self.guard = SafetyGuard(
            hw.safety,
            cfg.servo.min_deg,
            cfg.servo.max_deg,
            float(damper.servo_deg_for_damper(hw.safety.safe_damper_deg)),
            self.period_s,
        )
        self._warm_up()
        self.command_seq = 0
        self.requested: float | None = None
        self.previous_ankle: tuple[float, float] | None = None  # (time s, deg)
        self.loop = FixedRateLoop(hw.loop_rate_hz)
        self.display = ""

    def _warm_up(self) -> None:
        """One act() before the clock runs: a policy's first inference initialises torch
        (hundreds of ms), which must not land in the first control cycle."""
        z = np.zeros(1)
        self.controller.reset(1)
        self.controller.act(ControllerInput(z, z * np.nan, z, z, z, z, z + self.guard.safe_servo_deg))
        self.controller.reset(1)

    def _send(self, angle_deg: float, sensor_seq: int) -> bool:
        if self.dry_run:
            return False
        self.command_seq += 1
        return self.servo_link.write(
            encode(PacketType.SERVO, self.command_seq, servo_payload(angle_deg, sensor_seq))
        )

    def _controller_step(self, frame, now_s: float) -> tuple[list, float]:  # noqa: ANN001
        """Sensing and the controller on one frame; returns log fields and the request."""
        result = self.pipeline.process(channels_of(frame))
        t_frame = frame.time_ms * 1e-3 if frame.time_ms else now_s
        velocity = 0.0
        if self.previous_ankle is not None and math.isfinite(frame.ankle_deg):
            dt = t_frame - self.previous_ankle[0]
            velocity = (frame.ankle_deg - self.previous_ankle[1]) / dt if dt > 0 else 0.0
        self.previous_ankle = (t_frame, frame.ankle_deg)
        reading = ControllerInput(
            time_s=np.array([now_s]),
            gait_pct=np.array([np.nan]),
            force_rear_N=np.array([result.force_rear_N]),
            force_fore_N=np.array([result.force_fore_N]),
            theta_deg=np.array([frame.ankle_deg]),
            theta_dot_deg_s=np.array([velocity]),
            last_command_deg=np.array([self.guard.last_sent_deg]),
        )
        requested = float(self.controller.act(reading)[0])
        observation = getattr(getattr(self.controller, "builder", None), "out", None)
        obs_text = " ".join(f"{v:.5g}" for v in observation[0]) if observation is not None else ""
        for fault in result.faults:
            self.guard.counters.events.append(f"sensing: {fault}")
        fields = [
            result.force_rear_N,
            result.force_fore_N,
            result.stance.label,
            frame.ankle_deg,
            velocity,
            obs_text,
        ]
        self.display = (
            f"rear {result.force_rear_N:6.0f} N  fore {result.force_fore_N:6.0f} N  {result.stance.label:12s}"
        )
        return fields, requested

    def cycle(self, k: int, now_s: float) -> None:
        frame, fields = None, ["", "", "", "", "", ""]
        try:
            frames = self.sensors.poll()
            if frames:
                frame = frames[-1]
                self.guard.frame_arrived(now_s)
                fields, self.requested = self._controller_step(frame, now_s)
            command = self.guard.command(self.requested, now_s)
        except Exception as exc:  # noqa: BLE001 - any failure must reach the safe setting
            self.guard.fault(f"{type(exc).__name__}: {exc}")
            self.requested = None
            command = self.guard.safe_servo_deg
            self.guard.last_sent_deg = command
        sent = self._send(command, self.sensors.last_seq)
        self.acks.feed(self.servo_link.read_available())
        raw = channels_of(frame).tolist() if frame is not None else [""] * len(RAW_COLUMNS)
        self.log.write(
            [
                f"{now_s:.5f}",
                k,
                frame.time_ms if frame else "",
                self.sensors.last_seq if frame else "",
                *raw,
                *fields,
                "" if self.requested is None else f"{self.requested:.4f}",
                f"{command:.4f}",
                int(sent),
                int(self.guard.in_safe),
                ";".join(self.guard.take_events()),
            ]
        )
        if self.live and k % 10 == 0:
            s = self.loop.stats
            rate = s.cycles / max(now_s, 1e-9)
            drops = sum(self.sensors.drops().values())
            state = "SAFE" if self.guard.in_safe else "ctrl"
            sys.stderr.write(
                f"\r{self.display or 'waiting for sensor frames':40s} servo {command:6.1f} deg  "
                f"{state}  loop {rate:5.1f} Hz  drops {drops}   "
            )
            sys.stderr.flush()

    def run(self, duration_s: float | None = None) -> DeploySummary:
        self.loop.duration_s = duration_s
        stats: LoopStats
        try:
            stats = self.loop.run(self.cycle)
        except KeyboardInterrupt:
            self.loop.stop("SIGINT")
            stats = self.loop.stats
        finally:
            for _ in range(3):  # the safe setting, whatever happened
                self._send(self.guard.safe_servo_deg, self.sensors.last_seq)
                time.sleep(0.002)
            self.log.close()
            self.sensors.link.close()
            self.servo_link.close()
            if self.live:
                sys.stderr.write("\n")
        c = self.guard.counters
        safety = {
            k: getattr(c, k)
            for k in (
                "nan_commands",
                "clamped",
                "rate_limited",
                "watchdog_trips",
                "exceptions",
                "cycles_in_safe",
            )
        }
        return DeploySummary(
            stats.summary(),
            self.sensors.frames,
            self.sensors.drops(),
            safety,
            self.acks.counters.packets,
            self.loop.stop_reason,
        )
