"""`ankle deploy`: a controller on the prototype, through the same sensing stack as simulation.

A cycle runs when a fresh sensor frame arrives (or, with none, at the loop's tick and at the
watchdog's expiry): the latest fresh frame -> the sensing pipeline (force MLPs, stance
classifier, channel health) -> the controller (a policy builds its observation with the
environment's own `ObservationBuilder`) -> the safety layer -> the servo link. Only after the
command is out come the log row, the ACKs, the live line and the browser view, so none of them
adds latency. Before the loop the servo board's handshake starts a session (servo_channel.py);
fresh frames are new by their count and their board time (sensor_stream.py, board_clock.py).
Anything that raises in a cycle sends the safe setting; on exit (duration, Ctrl-C, SIGTERM)
the safe setting is sent and the log's last row says what was written; `open_deployer`, which
opened the links and the log, closes them on every path. A sensing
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
import gc
import json
import math
import signal
import sys
import time
from collections.abc import Iterator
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
from hardware.cycle_log import RAW_COLUMNS, CycleLog, CycleRecord, Sensed, tare_record_path
from hardware.force_models import SIMULATED_FOOT, force_model_dir
from hardware.framed import SensorFrame
from hardware.hardware_config import HardwareConfig
from hardware.link import SerialLink, is_board_device
from hardware.loop import ControlLoop, LoopStats, cpu_wakeup_latency, realtime
from hardware.safety import SafetyGuard, safe_servo_deg
from hardware.sensor_stream import SensorStream, channels_of
from hardware.servo_channel import ServoChannel
from hardware.web_view import LiveViews, SnapshotSink, ViewSnapshot
from sensing.magnetometer import max_field_step_uT
from sensing.pipeline import SensingPipeline, SensingResult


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
    servo: str  # what the servo link wrote and failed to write (ServoChannel.summary)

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
                self.servo,
            ]
        )


def counts_in_words(counts: dict[str, int]) -> str:
    """Non-zero counts as "rate limited 12, watchdog trips 1" (or "none"): a summary line a
    person reads, not a Python dict."""
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in counts.items() if v) or "none"


SAFETY_COUNTS = (
    "nan_commands",
    "clamped",
    "rate_limited",
    "watchdog_trips",
    "exceptions",
    "sensing_faults",
    "cycles_in_safe",
)


class Deployer:
    """The control cycle of one controller on the prototype (see module docstring): `run()`
    drives the control loop, `cycle()` is one pass from sensor frame to servo command, with the
    safety guard between the controller and the servo in every cycle. The links' supervision
    is `SensorStream`'s and `ServoChannel`'s, the log's formatting `CycleLog`'s; the deployer
    owns none of the links, the log or the view: whoever opened them closes them
    (`open_deployer`)."""

    def __init__(
        self,
        cfg: ProjectConfig,
        hw: HardwareConfig,
        controller: Controller,
        pipeline: SensingPipeline,
        sensor_link: SerialLink,
        servo_link: SerialLink,
        log: CycleLog,
        dry_run: bool = False,
        live: bool = False,
        view: SnapshotSink | None = None,
        tare_s: float = 0.0,
        force_models_note: str = "",
    ) -> None:
        self.cfg, self.hw, self.controller, self.pipeline = cfg, hw, controller, pipeline
        self.force_models_note = force_models_note  # which force models read the field, and why
        field_step_uT = max_field_step_uT(
            cfg.sensing.foot, hw.sensor.max_loading_rate_N_per_s, hw.sensor.frame_rate_hz
        )
        self.sensors = SensorStream(sensor_link, hw.sensor, hw.safety.frame_window_s, field_step_uT)
        self.servo = ServoChannel(servo_link, hw.link, dry_run)
        self.log = log
        if self.log.previous is not None:
            print(f"deploy: the previous log at {log.path} was kept as {self.log.previous.name}", flush=True)
        self.needs_angle = reads_ankle_angle(controller.observation_names)
        self.dry_run = dry_run
        self.views = LiveViews(view, live, hw.view.update_hz)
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
        self.requested: float | None = None
        self.last_frame_s = -math.inf  # loop time of the last fresh frame, trusted or not
        self.previous_ankle: tuple[float, float] | None = None  # (time s, deg)
        self.loop = ControlLoop(hw.loop_rate_hz)
        self.response_s: list[float] = []  # per frame: loop wake-up to command written
        self.last_sensed: Sensed | None = None  # the last fresh frame's sensing, for the views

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

    def _sensed(self, frame: SensorFrame, result: SensingResult, velocity: float) -> Sensed:
        """A frame's sensing for the log and the views (after its command is out; its sensing
        faults are already events, from the guard)."""
        # a frame whose sensing was not trusted never reached the controller
        observation = self.controller.last_observation if self.requested is not None else None
        ref = self.pipeline.reference.reference_uT
        shift = None
        if self.tare_reference_uT is not None and ref is not None:
            shift = float(np.max(np.abs(ref - self.tare_reference_uT)))
        return Sensed(
            result,
            frame.ankle_deg,
            velocity,
            None if observation is None else np.asarray(observation[0]),
            shift,
        )

    def tare(self) -> None:
        """The start-up tare: frames over `tare_s` with the damper held at the safe setting,
        then `SensingPipeline.tare` (a TareError, one line, when the foot moves or is loaded).
        The reference goes to stdout, the first cycle's events and `<log>.tare.json`."""
        from sensing.tare import TareError

        frames: list[np.ndarray] = []
        end_s = self.loop.now_s() + self.tare_s
        while (now_s := self.loop.now_s()) < end_s:
            self.servo.send(self.guard.safe_servo_deg, self.sensors.last_seq, now_s)
            self.servo.poll(now_s)
            frames.extend(channels_of(f) for f in self.sensors.poll(now_s))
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
        sensing, control and safety come before the command is written; the log, the servo
        link's ACKs and the views after it."""
        frame, step = None, None
        was_safe = self.guard.in_safe
        restart = False
        try:
            # stalled: frames that keep coming refused then ask the board for a new count
            frames = self.sensors.poll(now_s, now_s - self.last_frame_s > self.hw.safety.watchdog_s)
            if not frames and not due:
                return False
            if frames:
                frame = frames[-1]
                self.last_frame_s = now_s
                result, velocity, self.requested = self._controller_step(frame, now_s)
                step = (result, velocity)
            restart = self.requested is not None and not math.isfinite(self.requested)
            command = self.guard.command(self.requested, now_s)
        except Exception as exc:  # noqa: BLE001 - any failure must reach the safe setting
            command = self.guard.fault(f"{type(exc).__name__}: {exc}")
            self.requested, restart = None, True
        sent = self.servo.send(command, self.sensors.last_seq, now_s)
        if frame is not None:
            self.response_s.append(self.loop.now_s() - now_s)
        # the command is out; the rest of the cycle adds no latency
        sensed = None
        if step is not None:
            try:
                sensed = self._sensed(frame, *step)
            except Exception as exc:  # noqa: BLE001 - the log must not end the run
                self.guard.counters.events.append(f"log: {type(exc).__name__}: {exc}")
        if restart or (self.guard.in_safe and not was_safe):
            self.controller.reset(1)  # control resumes from a clean state, not a poisoned one
        self.servo.poll(now_s)
        valve_deg = self._log(now_s, k, frame, sensed, command, sent)
        if restart:
            self.requested = None  # logged once; the ticks until the next frame ask nothing
        if sensed is not None:
            self.last_sensed = sensed
        self._show(now_s, command, valve_deg)
        return True

    def _log(
        self, now_s: float, k: int | None, frame: SensorFrame | None, sensed: Sensed | None, command: float,
        sent: bool,
    ) -> float:
        """One log row (this cycle's events with it); returns the command's valve angle."""
        valve_deg = float(self.damper.damper_deg_from_servo(command))
        self.log.record(
            CycleRecord(
                now_s,
                k,
                frame,
                self.sensors.last_seq if frame is not None else None,
                sensed,
                self.requested,
                command,
                valve_deg,
                sent,
                self.guard.in_safe,
                self.guard.take_events(),
            )
        )
        return valve_deg

    def _stop_safe(self) -> None:
        """The safe setting, three times (a lost packet must not leave the damper where
        control left it), and a last log row that says what was actually written."""
        tries, written = 3, 0
        for _ in range(tries):
            written += self.servo.send(self.guard.safe_servo_deg, self.sensors.last_seq, self.loop.now_s())
            time.sleep(0.002)
        self.guard.in_safe, self.requested = True, None
        reason = self.loop.stop_reason or "start-up"
        if self.dry_run:
            text = f"stop: dry run, the safe setting not sent ({reason})"
        elif written:
            text = f"stop: safe setting sent, {written} of {tries} writes ({reason})"
        else:
            error = self.servo.link.last_error or "the port is away or the write timed out"
            text = f"stop: safe setting NOT sent, {tries} of {tries} writes failed: {error} ({reason})"
        self.guard.counters.events.append(text)
        self._log(self.loop.now_s(), None, None, None, self.guard.safe_servo_deg, written > 0)

    def _show(self, now_s: float, command: float, valve_deg: float) -> None:
        """The live views (when due), with the forces and stance of the last fresh frame."""
        if not self.views.due(now_s):
            return
        stats = self.loop.stats
        last = self.last_sensed.result if self.last_sensed is not None else None
        snapshot = ViewSnapshot(
            source="deploy",
            t_s=now_s,
            force_rear_N=last.force_rear_N if last is not None else math.nan,
            force_fore_N=last.force_fore_N if last is not None else math.nan,
            stance=last.stance.label if last is not None else "",
            servo_deg=command,
            valve_deg=valve_deg,
            in_safe=self.guard.in_safe,
            rate_hz=self.views.rate.update(stats.cycles, now_s),
            misses=stats.misses,
            drops=sum(self.sensors.drops().values()),
            backlog=self.sensors.backlog_frames,
            watchdog_trips=self.guard.counters.watchdog_trips,
        )
        self.views.show(snapshot)

    def _wake_by(self) -> float:
        """The watchdog's expiry while controlling: the loop wakes then even between ticks."""
        return math.inf if self.guard.in_safe else self.guard.watchdog_expiry_s() + 1e-4

    def run(self, duration_s: float | None = None) -> DeploySummary:
        """The servo board's handshake, the tare if asked, the loop; whatever happens, the safe
        setting at the end (the links and the log stay open: their owner closes them)."""
        self.loop.duration_s = duration_s
        stats: LoopStats
        try:
            with sigterm_interrupts(self.loop):
                if not self.dry_run:
                    self.servo.handshake(self.hw.link.handshake_timeout_s)
                if self.tare_s > 0:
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
                self.views.end()
        c = self.guard.counters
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
            {k: getattr(c, k) for k in SAFETY_COUNTS},
            self.servo.acks,
            self.loop.stop_reason,
            self.servo.summary(),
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


def check_controller(cfg: ProjectConfig, hw: HardwareConfig, controller_spec: str) -> Controller:
    """The controller, refused (ConfigError, one line) when it cannot run on the prototype:
    it needs the simulator, was trained at another rate, or observes an angle the stream lacks."""
    from agents.registry import make_controller

    check_deployable(controller_spec)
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
    return controller


def load_pipeline(
    cfg: ProjectConfig, hw: HardwareConfig, controller_spec: str, sensor_url: str, models: Path | None,
    tare_s: float,
) -> tuple[SensingPipeline, str]:
    """The sensing pipeline on the force models a deploy reads (looked up, never trained), and
    a line saying which they are and why."""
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
    return pipeline, f"force models: {model_dir} ({model_source}{caveat})"


@contextlib.contextmanager
def open_deployer(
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
) -> Iterator[Deployer]:
    """A deployer with everything it needs, checked before any port is opened (the controller,
    the force models, the safe setting, the URLs); then both links (each given
    `link.connect_timeout_s`) and the log are opened here and closed here on every path: a
    port that does not open, a deployer whose construction raises, or the run's end."""
    from hardware.link import check_url

    check_url(sensor_url, "--sensor-port")
    check_url(servo_url, "--servo-port")
    controller = check_controller(cfg, hw, controller_spec)
    pipeline, note = load_pipeline(cfg, hw, controller_spec, sensor_url, models, tare_s)
    with contextlib.ExitStack() as owned:
        sensor = owned.enter_context(SerialLink(sensor_url, hw.sensor.baud, hw.link, "--sensor-port"))
        servo = owned.enter_context(SerialLink(servo_url, hw.servo.baud, hw.link, "--servo-port"))
        cycle_log = owned.enter_context(CycleLog(log, hw.log_flush_every))
        yield Deployer(
            cfg,
            hw,
            controller,
            pipeline,
            sensor,
            servo,
            cycle_log,
            dry_run=dry_run,
            live=live,
            view=view,
            tare_s=tare_s,
            force_models_note=note,
        )
