"""`ankle emulate --board simavr`: the whole prototype in the loop, both firmwares in simavr.

The harness (`hardware/firmware/simavr/ankle_simavr.c`) runs the sensor streamer and the
servo receiver, built for the Uno, with ten simulated MLX90393 behind a TCA9548A on the
streamer's I2C bus. This module is its plant: the walk (`WalkModel`: the ankle model and the
foot's sensor session) stepped at the control rate in lockstep with the boards. At every
control step the harness reports the width of the last servo pulse; the plant turns it into
the servo angle (the receiver's map, 1000..2000 us over the travel), steps the ankle under it
and answers with the next instant's chip fields, ankle angle and temperature, which the chips
sample at the end of each conversion. The host's `ankle deploy`, unchanged, reads the
streamer's pty and commands the servo board's.

Time: the boards and the plant run in lockstep with each other (simulated time), and together
never ahead of the wall clock, because the deployer on the other side of the ptys runs on it
(its watchdog, its loop): a lockstep with the host would need a host that can be paused. The
harness reports how far it ever fell behind.

The servo model here has no latency of its own (`servo.latency_s` 0): the chain supplies it
(conversion, I2C, UART, host, servo UART, the next 20 ms servo frame); the slew limit stays.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.atomic_dir import write_file
from agents.project_config import ProjectConfig
from configs.schema import ConfigError
from envs.simulator import AnkleBatch
from hardware.hardware_config import HardwareConfig
from hardware.review import TRUTH_COLUMNS
from hardware.safety import safe_servo_deg
from hardware.walk_model import WalkModel

HARNESS = "ankle-simavr"
FIRMWARES = ("servo_receiver.elf", "sensor_streamer.elf")
CENTRE_US, SPAN_US = 1500.0, 1000.0  # the servo receiver's map over its travel
FAULT_KINDS = ("nack", "stuck", "error")


@dataclass
class BoardFault:
    """A fault at the board from `start_s` for `length_s` (on the run's clock): the harness
    line that sets it, and the one that clears it (None: a one-off, as a reset)."""

    start_s: float
    length_s: float
    on: str
    off: str | None


def parse_board_fault(spec: str) -> BoardFault:
    """`chipK-nack|stuck|error@START+LENGTH`, `bus-hang@START+LENGTH`, `sensor-reset@START`,
    `sensor-noise=P@START+LENGTH` or `servo-noise=P@START+LENGTH` (P: the share of bytes with
    a flipped bit); a ConfigError names what is wrong."""
    what, _, when = spec.partition("@")
    start_text, _, length_text = when.partition("+")
    try:
        start_s = float(start_text)
        length_s = float(length_text) if length_text else 0.0
    except ValueError:
        start_s = length_s = float("nan")
    if not (np.isfinite(start_s) and np.isfinite(length_s) and start_s >= 0 and length_s >= 0):
        raise ConfigError(f"--board-fault {spec!r}: needs @START+LENGTH in seconds, both >= 0")
    if what == "sensor-reset":
        return BoardFault(start_s, 0.0, "reset sensor", None)
    if what == "bus-hang":
        return BoardFault(start_s, length_s, "fault bus hang", "fault bus none")
    kind, _, share = what.partition("=")
    if kind in ("sensor-noise", "servo-noise"):
        try:
            p = float(share)
        except ValueError:
            p = float("nan")
        if not 0.0 <= p <= 1.0:
            raise ConfigError(f"--board-fault {spec!r}: the noise is a share of bytes 0..1")
        board = kind.split("-")[0]
        return BoardFault(start_s, length_s, f"noise {board} {p:g}", f"noise {board} 0")
    chip, _, fault = what.partition("-")
    if chip.startswith("chip") and chip[4:].isdigit() and int(chip[4:]) < 10 and fault in FAULT_KINDS:
        k = int(chip[4:])
        return BoardFault(start_s, length_s, f"fault chip {k} {fault}", f"fault chip {k} none")
    raise ConfigError(
        f"--board-fault {spec!r}: allowed chipK-nack|stuck|error (K 0..9), bus-hang, sensor-reset, "
        "sensor-noise=P, servo-noise=P, each @START+LENGTH"
    )


def harness_command(firmware_dir: Path, seed: int) -> list[str]:
    """The harness with both boards and this plant; a ConfigError if `make firmware` has not
    built them in `firmware_dir`."""
    missing = [n for n in (HARNESS, *FIRMWARES) if not (firmware_dir / n).is_file()]
    if missing:
        raise ConfigError(
            f"--firmware-dir {firmware_dir}: no {', '.join(missing)} there; build them with `make firmware`"
        )
    return [
        str(firmware_dir / HARNESS),
        str(firmware_dir / FIRMWARES[0]),
        "--sensor",
        str(firmware_dir / FIRMWARES[1]),
        "--plant",
        "--seed",
        str(seed),
    ]


@dataclass
class ChainRecord:
    """What the run saw, in simulated time (the control steps are the walk's `steps`): per
    sensor frame its conversion and its truth, per command its arrival, per servo pulse its
    width."""

    truth: list[tuple] = field(default_factory=list)  # as TRUTH_COLUMNS
    frames: list[tuple[float, int, float]] = field(default_factory=list)  # t_end, seq, t_conversion
    commands: list[tuple[float, int, float]] = field(default_factory=list)  # t_in, sensor seq, deg
    pulses: list[tuple[float, float]] = field(default_factory=list)  # rise, width us
    stalls: list[tuple[float, float]] = field(default_factory=list)  # when, ms behind real time


class SimavrPlant:
    """The harness process and the plant it runs in lockstep with (module docstring)."""

    def __init__(
        self,
        cfg: ProjectConfig,
        hw: HardwareConfig,
        firmware_dir: Path,
        seed: int = 0,
        rest_s: float = 0.0,
        faults: list[BoardFault] | None = None,
    ) -> None:
        self.command = harness_command(Path(firmware_dir), seed)
        # the chain is the servo's latency here; its slew stays
        cfg = cfg.model_copy(update={"servo": cfg.servo.model_copy(update={"latency_s": 0.0})})
        self.cfg, self.hw = cfg, hw
        self.dt_s = 1.0 / cfg.integrator.control_rate_hz
        self.travel_deg = hw.servo.travel_deg
        self.safe_deg = safe_servo_deg(cfg, hw)
        rng = np.random.default_rng(seed)
        batch = AnkleBatch(cfg, 1)
        batch.reset(seeds=[seed])
        self.walk = WalkModel(cfg, batch, np.random.default_rng(int(rng.integers(2**63))), rest_s)
        self.faults = sorted(faults or [], key=lambda f: f.start_s)
        self.record = ChainRecord()
        self.proc: subprocess.Popen | None = None
        self.harness_note = ""
        self.returncode: int | None = None  # the harness's, once closed (1: a firmware crashed)
        # the last two samples sent: t, values, rear N, fore N, ankle deg
        self._sample: tuple[float, np.ndarray, float, float, float] | None = None
        self._previous_sample: tuple[float, np.ndarray, float, float, float] | None = None
        self._label = -1  # the stride label of the last sample

    def servo_deg(self, width_us: float) -> float:
        """The angle the servo turns to for a pulse (0: no pulse yet, the safe angle)."""
        if width_us <= 0.0:
            return self.safe_deg
        return (width_us - CENTRE_US) / SPAN_US * self.travel_deg

    def start(self) -> dict[str, str]:
        """Start the harness and give it the first sample; the ports its boards are on."""
        self.proc = subprocess.Popen(
            self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        line = ""
        while not line.startswith("{"):
            line = self.proc.stdout.readline()
            if not line:
                raise OSError(f"ankle-simavr did not start: {self.proc.stderr.read().strip()[:300]}")
        ports = json.loads(line)
        self._send(self._sample_line(0.0))
        return {"sensor_port": ports["sensor_port"], "servo_port": ports["servo_port"]}

    def _send(self, text: str) -> None:
        self.proc.stdin.write(text)
        self.proc.stdin.flush()

    def _sample_line(self, t_s: float) -> str:
        """The walk's present instant, for the harness at simulated time t_s."""
        values, (rear, fore, _, label) = self.walk.at(0.0)
        ankle = self.walk.ankle_deg()
        self._previous_sample, self._sample = self._sample, (t_s, values, rear, fore, ankle)
        self._label = label
        fields = " ".join(f"{v:.3f}" for v in values[:, 1:].reshape(-1))
        return f"sample {t_s:.6f} {ankle:.4f} {values[0, 0]:.3f} {fields}\n"

    def _truth_at(self, t_s: float) -> tuple[float, ...]:
        """True rear, fore force and ankle at t_s, between the last two samples, and the
        stride's label."""
        if self._previous_sample is None:
            return (*self._sample[2:], self._label)
        (t0, _, *a), (t1, _, *b) = self._previous_sample, self._sample
        f = min(max((t_s - t0) / (t1 - t0), 0.0), 1.0) if t1 > t0 else 1.0
        return (*((1 - f) * np.array(a) + f * np.array(b)), self._label)

    def _step(self, t_s: float, width_us: float, clock_s: float) -> str:
        """The control step at t_s under the last pulse; the lines to send back."""
        first = self.record.commands[0][0] if self.record.commands else None
        servo = self.servo_deg(width_us)
        self.walk.step(servo, t_s - first if first is not None else -np.inf, t_s + self.dt_s)
        lines = []
        while self.faults and self.faults[0].start_s <= clock_s:
            fault = self.faults.pop(0)
            lines.append(fault.on + "\n")
            if fault.off is not None:
                self.faults.append(BoardFault(fault.start_s + fault.length_s, 0.0, fault.off, None))
                self.faults.sort(key=lambda f: f.start_s)
        return "".join(lines) + self._sample_line(t_s + self.dt_s)

    def run(self, duration_s: float, from_first_command: bool = False) -> None:
        """Play the walk for duration_s of simulated time (counted from the first servo
        command if asked), then stop the harness."""
        r = self.record
        start_s: float | None = None
        conversion: tuple[float, tuple[float, ...]] | None = None  # chip 0's last: when, truth then
        for line in self.proc.stdout:
            kind, *parts = line.split()
            if kind == "step":
                t_s = float(parts[0])
                if start_s is None and (not from_first_command or r.commands):
                    start_s = r.commands[0][0] if from_first_command else t_s
                clock = -np.inf if start_s is None else t_s - start_s
                if clock >= duration_s:
                    break
                self._send(self._step(t_s, float(parts[1]), clock))
            elif kind == "conv":  # the samples sent last bracket it: its truth now
                t_conv = float(parts[0])
                conversion = (t_conv, self._truth_at(t_conv))
            elif kind == "frame" and conversion is not None:
                t_end, seq = float(parts[0]), int(parts[1])
                r.frames.append((t_end, seq, conversion[0]))
                r.truth.append((seq, t_end, *conversion[1]))
            elif kind == "command":
                r.commands.append((float(parts[0]), int(parts[1]), float(parts[2])))
            elif kind == "pulse":
                r.pulses.append((float(parts[0]), float(parts[1])))
            elif kind == "stall":
                r.stalls.append((float(parts[0]), float(parts[1])))
        self.close()

    def close(self) -> None:
        """Stop the harness (the end of its stdin ends it) and keep its last words."""
        if self.proc is None:
            return
        with contextlib.suppress(BrokenPipeError):
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            self.proc.wait(timeout=10)
        self.harness_note = self.proc.stderr.read().strip()
        self.returncode = self.proc.returncode
        self.proc = None

    def write_truth(self, path: Path) -> Path:
        """The truth CSV (`ankle review --truth` reads it, as the emulator's), the control
        steps beside it (suffix .steps.csv, returned) and the chain's events (.chain.json:
        frames, commands, pulses, stalls), each replaced atomically."""
        truth = np.array(self.record.truth, dtype=float).reshape(-1, len(TRUTH_COLUMNS))
        write_file(Path(path), ",".join(TRUTH_COLUMNS) + "\n" + "".join(
            f"{int(s)},{t:.6f},{a:.3f},{b:.3f},{c:.4f},{int(label)}\n" for s, t, a, b, c, label in truth
        ))
        steps = Path(path).with_suffix(".steps.csv")
        self.walk.write_steps(steps)
        r = self.record
        chain = {
            "frames": r.frames, "commands": r.commands, "pulses": r.pulses, "stalls": r.stalls,
            "harness": self.harness_note,
        }
        write_file(Path(path).with_suffix(".chain.json"), json.dumps(chain))
        return steps
