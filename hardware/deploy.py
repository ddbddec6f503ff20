"""`ankle deploy`: a controller on the prototype, through the same sensing stack as simulation.

A cycle runs when a fresh sensor frame arrives (or, with none, at the loop's tick and at the
watchdog's expiry): the latest fresh frame -> the sensing pipeline (force MLPs, stance
classifier, channel health) -> the controller (a policy builds its observation with the
environment's own `ObservationBuilder`) -> the safety layer -> the servo link. Only after the
command is out come the log row, the ACKs, the live line and the browser view, so none of them
adds latency. Anything that raises in a cycle sends the safe setting; on exit (duration,
Ctrl-C, SIGTERM) the safe setting is sent, logged, and the log flushed and closed. A sensing
fault (a stuck or saturated channel, an ankle angle the controller needs and the frame lacks)
holds the safe setting like a stalled stream; whenever the guard goes safe, or the controller
asks for a non-finite angle or raises, the controller's state (phase, history, filters)
restarts, so one bad frame cannot poison the rest of the run. The servo's limits are the
hardware configuration's (`servo:`), never a bundle's. A previous log at the same path is
kept (renamed with its time), not overwritten.

Servo degrees (-60..60, what the servo board is sent) and valve degrees (0..270, the damper's
adjustment, what the configs and controllers speak) are both logged and shown.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import gc
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.atomic_dir import write_file
from agents.bundle import bundle_dir_of
from agents.controllers import Controller, ControllerInput
from agents.project_config import ProjectConfig
from agents.registry import NOT_DEPLOYABLE
from configs.schema import ConfigError
from envs.damper import Damper
from envs.observation import reads_ankle_angle
from hardware.force_models import SIMULATED_FOOT, force_model_dir
from hardware.framed import FramedReader, PacketType, SensorFrame, encode, servo_payload
from hardware.hardware_config import HardwareConfig
from hardware.link import SerialLink, is_board_device
from hardware.loop import ControlLoop, LoopStats, cpu_wakeup_latency, realtime
from hardware.safety import SafetyGuard, safe_servo_deg
from hardware.sensor_stream import SensorStream, channels_of
from hardware.web_view import RateMeter, SnapshotSink, ViewSnapshot
from sensing.magnetometer import CHANNEL_NAMES
from sensing.pipeline import SensingPipeline, SensingResult

RAW_COLUMNS = tuple(f"{module}_{c}" for module in ("rear", "fore") for c in CHANNEL_NAMES)
SENSED_COLUMNS = (
    "force_rear_N",
    "force_fore_N",
    "stance",
    "ankle_deg",
    "ankle_vel_deg_s",
    "observation",
    "rezero",
    "reference_shift_uT",  # re-zeroing in swing on this frame; max |reference - tare's|
)
LOG_COLUMNS = (
    "time_s",
    "cycle",
    "frame_time_ms",
    "frame_seq",
    *RAW_COLUMNS,
    *SENSED_COLUMNS,
    "requested_servo_deg",
    "command_servo_deg",
    "command_valve_deg",
    "sent",
    "in_safe",
    "events",
)



def keep_previous(path: Path) -> Path | None:
    """Move an earlier run's file at `path` aside, named by its modification time (and its
    tare record with it), so a new run never overwrites collected data; returns the new name."""
    if not path.exists():
        return None
    stamp = time.strftime("%Y%m%dT%H%M%S", time.localtime(path.stat().st_mtime))
    kept = path.with_name(f"{path.stem}.{stamp}{path.suffix}")
    n = 1
    while kept.exists():
        kept, n = path.with_name(f"{path.stem}.{stamp}-{n}{path.suffix}"), n + 1
    os.replace(path, kept)
    tare = tare_record_path(path)
    if tare.exists():
        os.replace(tare, tare_record_path(kept))
    return kept


def tare_record_path(log_path: Path) -> Path:
    """Where a deploy's start-up tare is recorded: beside its log."""
    return log_path.with_name(log_path.name + ".tare.json")


class CycleLog:
    """Every cycle as a CSV row (LOG_COLUMNS: *_servo_deg are servo degrees, -60..60,
    command_valve_deg the valve adjustment they give, 0..270; `events` holds "kind: detail"
    entries separated by ";"); flushed every `flush_every` rows so that a crash loses at most
    those rows, and fsynced on close. An earlier log at the path is kept (`previous`)."""

    def __init__(self, path: Path, flush_every: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.previous = keep_previous(self.path)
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
    """What a deploy did, for the closing lines and the tests."""

    loop: dict[str, float]
    frames: int
    drops: dict[str, int]
    backlog_frames: int
    safety: dict[str, int]
    acks: int
    stop_reason: str

    def text(self) -> str:
        loop = self.loop
        return "\n".join(
            [
                f"stopped: {self.stop_reason}",
                f"cycles {loop['cycles']} ({loop['frame_cycles']} on a frame, {loop['tick_cycles']} on the "
                f"tick), missed ticks {loop['misses']}, work p50 {loop['work_p50_ms']:.2f} ms "
                f"p99 {loop['work_p99_ms']:.2f} ms; frame to command written "
                f"p50 {loop['response_p50_ms']:.3f} ms p99 {loop['response_p99_ms']:.3f} ms",
                f"fresh sensor frames {self.frames}, drops during the run: {counts_in_words(self.drops)}; "
                f"start-up backlog {self.backlog_frames} frames (stale, not acted on)",
                f"safety: {counts_in_words(self.safety)}; servo acks {self.acks}",
            ]
        )


def counts_in_words(counts: dict[str, int]) -> str:
    """Non-zero counts as "rate limited 12, watchdog trips 1" (or "none"): a summary line a
    person reads, not a Python dict."""
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in counts.items() if v) or "none"


class Deployer:
    """Runs one controller on the prototype's two links (see module docstring): `run()` drives
    the control loop, `cycle()` is one pass from sensor frame to servo command. The safety
    guard stands between the controller and the servo in every cycle."""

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
        view: SnapshotSink | None = None,
        tare_s: float = 0.0,
        force_models_note: str = "",
    ) -> None:
        self.cfg, self.hw, self.controller, self.pipeline = cfg, hw, controller, pipeline
        self.force_models_note = force_models_note  # which force models read the field, and why
        self.sensors = SensorStream(sensor_link, hw.sensor)
        self.servo_link = servo_link
        self.acks = FramedReader()
        self.log = CycleLog(log_path, hw.log_flush_every)
        if self.log.previous is not None:
            print(f"deploy: the previous log at {log_path} was kept as {self.log.previous.name}", flush=True)
        self.needs_angle = reads_ankle_angle(controller.observation_names)
        self.dry_run, self.live = dry_run, live
        self.view = view
        self.tare_s = tare_s  # start-up rest for the tare (sensing/tare.py); 0: none
        self.tare_reference_uT: np.ndarray | None = None
        self.damper = Damper(cfg.damper, cfg.servo)
        self.period_s = 1.0 / hw.loop_rate_hz
        self.guard = SafetyGuard(
            hw.safety,
            hw.servo.min_deg,
            hw.servo.max_deg,
            safe_servo_deg(cfg, hw),
            self.period_s,
        )
        self._warm_up()
        gc.collect()  # once, at start-up: the loop then freezes what is left (loop.steady_heap)
        self.command_seq = 0
        self.requested: float | None = None
        self.last_frame_s = -math.inf  # loop time of the last fresh frame, trusted or not
        self.previous_ankle: tuple[float, float] | None = None  # (time s, deg)
        self.loop = ControlLoop(hw.loop_rate_hz)
        self.snapshot: ViewSnapshot | None = None
        self.response_s: list[float] = []  # per frame: loop wake-up to command written
        self._next_show_s = 0.0
        self._show_every_s = 1.0 / hw.view.update_hz
        self.rate = RateMeter()
        self._sensed = (math.nan, math.nan, "")  # the last fresh frame's forces and stance, for the views

    def _warm_up(self) -> None:
        """The whole cycle's code once before the clock runs (on a copy of the pipeline, whose
        state must start fresh), so that compiling or loading compiled code (numba) and a
        policy's first inference do not land in the first control cycles."""
        with contextlib.suppress(ValueError):  # a tared model refuses frames before its tare
            chips = len(RAW_COLUMNS) // 3  # with the chips' temperature, as the cycles call it
            copy.deepcopy(self.pipeline).process(np.zeros(len(RAW_COLUMNS)), np.full(chips, 25.0))
        self.damper.damper_deg_from_servo(self.guard.safe_servo_deg)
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

    def _ankle_velocity_deg_s(self, t_frame_s: float, ankle_deg: float) -> float:
        """Backward difference of the encoder angle over the board's own frame times (not
        envs.encoder's fixed-period estimator: cycles here follow frames, at any rate)."""
        if not math.isfinite(ankle_deg):
            return 0.0  # a stream without the encoder (or a lost angle) gives no velocity
        velocity = 0.0
        if self.previous_ankle is not None:
            dt = t_frame_s - self.previous_ankle[0]
            velocity = (ankle_deg - self.previous_ankle[1]) / dt if dt > 0 else 0.0
        self.previous_ankle = (t_frame_s, ankle_deg)
        return velocity

    def _untrusted(self, frame: SensorFrame, result: SensingResult) -> str:
        """Why a fresh frame's sensing cannot steer the controller ("" when it can)."""
        if result.faults:
            return "; ".join(result.faults)
        if not (math.isfinite(result.force_rear_N) and math.isfinite(result.force_fore_N)):
            return f"forces not finite (rear {result.force_rear_N}, fore {result.force_fore_N})"
        if self.needs_angle and not math.isfinite(frame.ankle_deg):
            seq = self.sensors.last_seq
            return f"ankle angle {frame.ankle_deg} in frame {seq}, which the controller observes"
        return ""

    def _controller_step(
        self, frame: SensorFrame, now_s: float
    ) -> tuple[SensingResult, float, float | None]:
        """Sensing and the controller on one frame, nothing else (it is on the frame-to-command
        path); returns the sensing result, the ankle velocity and the request (None, and the
        guard told, when the frame's sensing is not to be trusted)."""
        result = self.pipeline.process(channels_of(frame), frame.values[:, 0])  # chips' temperature
        fault = self._untrusted(frame, result)
        if fault:
            self.guard.sensing_fault(fault)
            return result, math.nan, None
        self.guard.frame_arrived(now_s)
        t_frame = frame.time_ms * 1e-3 if frame.time_ms else now_s
        velocity = self._ankle_velocity_deg_s(t_frame, frame.ankle_deg)
        # one array, its rows ControllerInput's fields in order (one allocation, not seven)
        rows = np.array(
            [
                [now_s],
                [np.nan],  # no gait clock on the prototype
                [result.force_rear_N],
                [result.force_fore_N],
                [frame.ankle_deg],
                [velocity],
                [self.guard.last_sent_deg],
            ]
        )
        return result, velocity, float(self.controller.act(ControllerInput(*rows))[0])

    def _sensed_fields(self, frame: SensorFrame, result: SensingResult, velocity: float) -> list:
        """The log's SENSED_COLUMNS of a frame's cycle (after its command is out; its sensing
        faults are already events, from the guard)."""
        # a frame whose sensing was not trusted never reached the controller
        observation = self.controller.last_observation if self.requested is not None else None
        return [
            result.force_rear_N,
            result.force_fore_N,
            result.stance.label,
            frame.ankle_deg,
            velocity,
            " ".join(f"{v:.5g}" for v in observation[0]) if observation is not None else "",
            int(result.rezeroed),
            self._reference_shift_uT(),
        ]

    def _reference_shift_uT(self) -> str:
        """How far re-zeroing has moved the reference from the tare's, for the log."""
        ref = self.pipeline.reference.reference_uT
        if self.tare_reference_uT is None or ref is None:
            return ""
        return f"{float(np.max(np.abs(ref - self.tare_reference_uT))):.2f}"

    def tare(self) -> None:
        """The start-up tare: frames over `tare_s` with the damper held at the safe setting,
        then `SensingPipeline.tare` (a TareError, one line, when the foot moves or is loaded).
        The reference goes to stdout, the first cycle's events and `<log>.tare.json`."""
        from sensing.tare import TareError

        frames: list[np.ndarray] = []
        end_s = time.monotonic() + self.tare_s
        while time.monotonic() < end_s:
            self._send(self.guard.safe_servo_deg, self.sensors.last_seq)
            frames.extend(channels_of(f) for f in self.sensors.poll())
            time.sleep(self.period_s)
        if len(frames) < 2:
            raise TareError(
                f"--tare-s {self.tare_s:g}: {len(frames)} sensor frame(s) in the tare; check --sensor-port"
            )
        report = self.pipeline.tare(np.array(frames))
        self.tare_reference_uT = report.reference_uT
        text = (
            f"tare: {report.frames} frames over {self.tare_s:g} s, max channel SD "
            f"{report.max_sd_uT:.1f} uT, reference saved in {self.log.path.name}.tare.json"
        )
        print(text, flush=True)
        self.guard.counters.events.append(text)
        record = {
            "frames": report.frames,
            "seconds": self.tare_s,
            "max_sd_uT": report.max_sd_uT,
            "reference_uT": dict(zip(RAW_COLUMNS, report.reference_uT.tolist())),
        }
        write_file(tare_record_path(self.log.path), json.dumps(record, indent=1))

    def cycle(self, k: int, now_s: float, due: bool = True) -> bool:
        """One cycle at loop time now_s: read the sensor link, and if a fresh frame came (or
        the deadline is `due`) compute and send a command. Returns whether a cycle ran. Only
        sensing, control and safety come before the command is written; the log fields, ACKs
        and views after it."""
        frame, sensed = None, None
        was_safe = self.guard.in_safe
        restart = False
        if now_s - self.last_frame_s > self.hw.safety.watchdog_s:
            # the board may have restarted and count from 0 again (PROTOCOL.md): while no
            # fresh frame comes (a silent link, not a faulted one), the next is accepted
            self.sensors.forget_sequence()
        try:
            frames = self.sensors.poll()
            if not frames and not due:
                return False
            if frames:
                frame = frames[-1]
                self.last_frame_s = now_s
                result, velocity, self.requested = self._controller_step(frame, now_s)
                sensed = (result, velocity)
            restart = self.requested is not None and not math.isfinite(self.requested)
            command = self.guard.command(self.requested, now_s)
        except Exception as exc:  # noqa: BLE001 - any failure must reach the safe setting
            command = self.guard.fault(f"{type(exc).__name__}: {exc}")
            self.requested, restart = None, True
        sent = self._send(command, self.sensors.last_seq)
        if frame is not None:
            self.response_s.append(self.loop.now_s() - now_s)
        # the command is out; the rest of the cycle adds no latency
        fields = [""] * len(SENSED_COLUMNS)
        if sensed:
            try:
                fields = self._sensed_fields(frame, *sensed)
            except Exception as exc:  # noqa: BLE001 - the log must not end the run
                self.guard.counters.events.append(f"log: {type(exc).__name__}: {exc}")
        if restart or (self.guard.in_safe and not was_safe):
            self.controller.reset(1)  # control resumes from a clean state, not a poisoned one
        self.acks.feed(self.servo_link.read_available())
        valve_deg = self._log_row(now_s, k, frame, fields, command, sent)
        if restart:
            self.requested = None  # logged once; the ticks until the next frame ask nothing
        if fields[0] != "":  # the sensing of a fresh frame completed
            self._sensed = (float(fields[0]), float(fields[1]), str(fields[2]))
        self._show(now_s, command, valve_deg)
        return True

    def _log_row(
        self, now_s: float, k: int | str, frame: SensorFrame | None, fields: list, command: float, sent: bool
    ) -> float:
        """One log row (this cycle's events with it); returns the command's valve angle."""
        valve_deg = float(self.damper.damper_deg_from_servo(command))
        raw = channels_of(frame).tolist() if frame is not None else [""] * len(RAW_COLUMNS)
        self.log.write(
            [
                f"{now_s:.6f}",
                k,
                frame.time_ms if frame else "",
                self.sensors.last_seq if frame else "",
                *raw,
                *fields,
                "" if self.requested is None else f"{self.requested:.4f}",
                f"{command:.4f}",
                f"{valve_deg:.3f}",
                int(sent),
                int(self.guard.in_safe),
                ";".join(self.guard.take_events()),
            ]
        )
        return valve_deg

    def _stop_safe(self) -> None:
        """The safe setting, three times (a lost packet must not leave the damper where
        control left it), and a last log row that says so."""
        sent = False
        for _ in range(3):
            sent = self._send(self.guard.safe_servo_deg, self.sensors.last_seq) or sent
            time.sleep(0.002)
        self.guard.in_safe, self.requested = True, None
        self.guard.counters.events.append(f"stop: safe setting sent ({self.loop.stop_reason or 'start-up'})")
        no_frame = [""] * len(SENSED_COLUMNS)
        self._log_row(self.loop.now_s(), "", None, no_frame, self.guard.safe_servo_deg, sent)

    def _show(self, now_s: float, command: float, valve_deg: float) -> None:
        """The live views, at most `view.update_hz` times a second, from any cycle (so a stall
        shows as SAFE at once), with the forces and stance of the last fresh frame; never waits."""
        if now_s < self._next_show_s or not (self.live or self.view is not None):
            return
        self._next_show_s = now_s + self._show_every_s
        stats = self.loop.stats
        rear, fore, stance = self._sensed
        self.snapshot = ViewSnapshot(
            source="deploy",
            t_s=now_s,
            force_rear_N=float(rear),
            force_fore_N=float(fore),
            stance=stance,
            servo_deg=command,
            valve_deg=valve_deg,
            in_safe=self.guard.in_safe,
            rate_hz=self.rate.update(stats.cycles, now_s),
            misses=stats.misses,
            drops=sum(self.sensors.drops().values()),
            backlog=self.sensors.backlog_frames,
            watchdog_trips=self.guard.counters.watchdog_trips,
        )
        if self.view is not None:
            self.view.publish(self.snapshot)
        if self.live:
            sys.stderr.write(self.snapshot.line())
            sys.stderr.flush()

    def _wake_by(self) -> float:
        """The watchdog's expiry while controlling: the loop wakes then even between ticks."""
        return math.inf if self.guard.in_safe else self.guard.watchdog_expiry_s() + 1e-4

    def run(self, duration_s: float | None = None) -> DeploySummary:
        self.loop.duration_s = duration_s
        stats: LoopStats
        try:
            if self.tare_s > 0:
                with sigterm_interrupts(self.loop):
                    self.tare()
            with (
                realtime(self.hw.realtime_priority) as note,
                cpu_wakeup_latency(self.hw.cpu_wakeup_latency_us) as idle_note,
            ):
                for line in (note, idle_note):
                    if line:
                        print(line, file=sys.stderr, flush=True)
                stats = self.loop.run(self.cycle, self.sensors.link.fileno, self._wake_by)
        except KeyboardInterrupt:
            self.loop.stop("SIGINT")
            stats = self.loop.stats
        finally:
            try:
                self._stop_safe()  # whatever happened
            finally:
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
                "sensing_faults",
                "cycles_in_safe",
            )
        }
        response_ms = 1e3 * np.array(self.response_s or [np.nan])
        loop = stats.summary() | {
            "response_p50_ms": float(np.percentile(response_ms, 50)),
            "response_p99_ms": float(np.percentile(response_ms, 99)),
        }
        return DeploySummary(
            loop,
            self.sensors.frames,
            self.sensors.drops(),
            self.sensors.backlog_frames,
            safety,
            self.acks.counters.packets,
            self.loop.stop_reason,
        )


@contextlib.contextmanager
def sigterm_interrupts(loop: ControlLoop):  # noqa: ANN201 - a generator context manager
    """SIGTERM as Ctrl-C while it is held (the tare, before the loop's own handlers), so a
    terminated deploy still reaches the safe setting and closes its log; the loop records
    SIGTERM as the reason."""

    def interrupt(_signum: int, _frame: object) -> None:
        loop.stop("SIGTERM")
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def check_servo_matches(cfg: ProjectConfig, hw: HardwareConfig) -> None:
    """Refuse a project configuration (a bundle's own included) that assumes another servo
    than the prototype's: its commands would mean other valve angles."""
    for name in ("travel_deg", "gear_ratio"):
        assumed, built = getattr(cfg.servo, name), getattr(hw.servo, name)
        if not math.isclose(assumed, built, rel_tol=1e-9):
            raise ConfigError(
                f"servo.{name}={assumed:g} in the project configuration, but the prototype's is "
                f"{built:g} (hardware config servo.{name}); deploy under the prototype's servo"
            )


def check_deployable(controller_spec: str) -> None:
    """Refuse, in one line, a controller that needs what only the simulator has."""
    why = NOT_DEPLOYABLE.get(controller_spec)
    if why is not None:
        raise ConfigError(f"--controller {controller_spec}: cannot run on the prototype: it {why}")


def build_deployer(
    cfg: ProjectConfig,
    hw: HardwareConfig,
    controller_spec: str,
    sensor_url: str,
    servo_url: str,
    log: Path,
    dry_run: bool = False,
    live: bool = False,
    models: Path | None = None,
    view: SnapshotSink | None = None,
    tare_s: float = 0.0,
) -> Deployer:
    """Everything a deploy needs, checked before any port is opened: the controller (and what
    it observes against what the stream carries), the force models (looked up, never
    trained), the safe setting, the URLs; then both links, each given `link.connect_timeout_s`."""
    from agents.registry import make_controller
    from hardware.link import check_url

    check_deployable(controller_spec)
    check_url(sensor_url, "--sensor-port")
    check_url(servo_url, "--servo-port")
    check_servo_matches(cfg, hw)
    safe_servo_deg(cfg, hw)
    controller = make_controller(controller_spec, cfg)
    trained = getattr(controller, "info", {})  # a policy's bundle records its training rate
    control_rate_hz = float(trained.get("control_rate_hz", cfg.integrator.control_rate_hz))
    if controller_spec.startswith("policy:") and not math.isclose(hw.loop_rate_hz, control_rate_hz):
        raise ConfigError(
            f"loop_rate_hz={hw.loop_rate_hz:g}: the policy was trained at integrator.control_rate_hz="
            f"{control_rate_hz:g} (its history and filters count steps of that length); deploy at that rate"
        )
    needs_angle = reads_ankle_angle(controller.observation_names)
    if needs_angle and (hw.sensor.protocol == "anyskin" or not hw.ankle_angle_in_frames):
        raise ConfigError(
            f"controller {controller_spec}: the policy observes the ankle angle (or terms made "
            f"from it), but the sensor stream ({hw.sensor.protocol}, "
            f"ankle_angle_in_frames={hw.ankle_angle_in_frames}) carries none"
        )
    bundle = None
    if controller_spec.startswith("policy:"):
        bundle = bundle_dir_of(controller_spec.partition(":")[2])
    model_dir, model_source = force_model_dir(cfg, models, bundle)
    caveat = ""
    if model_source == SIMULATED_FOOT:
        if is_board_device(sensor_url):
            raise ConfigError(
                f"--force-models: the sensor port {sensor_url} is a board, and the only force models "
                f"found are the simulated foot's ({model_dir}); train the foot's own with `ankle "
                "sensing train` and pass --force-models DIR"
            )
        caveat = "; right for the emulator only, a real foot needs --force-models"
    pipeline = SensingPipeline.load(
        model_dir / "rear",
        model_dir / "fore",
        cfg.sensing.stance,
        cfg.sensing.tare,
        hw.loop_rate_hz,
        hw.sensor.max_field_uT,
    )
    if pipeline.needs_tare and tare_s <= 0:
        raise ConfigError(
            f"--tare-s {tare_s:g}: the force models in {model_dir} are tared; they need a tare > 0 s"
        )
    sensor = SerialLink(sensor_url, hw.sensor.baud, hw.link, "--sensor-port")
    servo = SerialLink(servo_url, hw.servo.baud, hw.link, "--servo-port")
    try:
        sensor.connect()
        servo.connect()
    except BaseException:
        sensor.close()
        servo.close()
        raise
    return Deployer(
        cfg,
        hw,
        controller,
        pipeline,
        sensor,
        servo,
        log,
        dry_run=dry_run,
        live=live,
        view=view,
        tare_s=tare_s,
        force_models_note=f"force models: {model_dir} ({model_source}{caveat})",
    )
