"""`ankle emulate`: the whole prototype with no hardware attached.

Two pseudo-terminals (or two TCP sockets, `--transport socket`) stand in for the sensing
board and the servo board. The emulator walks the ankle model under the gait input at the
control rate, makes each stride's raw channels with the magnetometer simulator, and sends
sensor frames in either protocol at the sensor board's own rate (`--frame-rate-hz`, default
the control rate; between control steps the channels, forces and ankle angle are interpolated
linearly, as a faster board sees them), reads servo commands (framed protocol) and applies
them through the servo's latency and slew, and acknowledges each one.

The whole run is one sensor session (`SensorSession`), as on the prototype: its offsets are
drawn once, and its drift, temperature path, hysteresis and creep carry on from stride to
stride; the frames carry the session's temperature. With `--rest-s` the foot first rests
unloaded (the ankle still, the session read at zero force) until that long after the first
servo command, so `ankle deploy --tare-s` can take its tare, then walks.

Faults on request: stalls, garbage bytes, dropped frames, unplug and replug (the sensor
pseudo-terminal closes and a new one opens under the same link name).

With a scenario set (`--scenario`, e.g. a walk: envs/walks.py) the ankle walks that set's
first subject and walk for the seed, as `ankle compare` would, so `ankle deploy` meets ramps,
stairs, standing and speed changes.

It records, per frame, the true forces, the ankle angle, the label of the stride walked
(envs.walks.STRIDE_LABELS, -1 outside walks) and when the frame left, and per command when it
came back, so tests and `ankle bench deploy` can check tracking and latency end to end.
"""

from __future__ import annotations

import contextlib
import gc
import io
import json
import os
import select
import socket
import subprocess
import sys
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.atomic_dir import write_file
from agents.project_config import ProjectConfig
from envs.damper import Damper
from envs.env_core import episode_generator, reset_episodes
from envs.scenario_sets import ScenarioSet
from envs.simulator import AnkleBatch
from hardware.anyskin import encode_anyskin
from hardware.framed import (
    SEQ_MODULUS,
    SEQ_WINDOW,
    FramedReader,
    Packet,
    PacketType,
    ack_payload,
    encode,
    parse_servo,
    parse_welcome,
    sensor_payload,
    welcome_payload,
)
from hardware.hardware_config import HardwareConfig
from hardware.loop import steady_heap
from hardware.safety import safe_servo_deg
from hardware.walk_model import StrideSamples, WalkModel
from hardware.web_view import LiveViews, SnapshotSink, ViewSnapshot
from sensing.stance import Stance, classify

COMMAND_TIMEOUT_S = 0.1  # the servo firmware's: no command this long, the safe angle
FIRST_COMMAND_WAIT_S = 60.0  # Faults.from_first_command: how long to wait for a deployer


@dataclass
class Faults:
    """Fault injection: stall windows (start s, length s), garbage bursts per second, the
    share of frames dropped, unplug windows (start s, length s), and whether their clock starts
    at the first servo command."""

    stalls: list[tuple[float, float]] = field(default_factory=list)
    garbage_per_s: float = 0.0
    drop_fraction: float = 0.0
    unplugs: list[tuple[float, float]] = field(default_factory=list)
    # count the windows (and the run's duration) from the first servo command, so that the
    # deployer's start-up time does not shift them
    from_first_command: bool = False

    @staticmethod
    def within(windows: list[tuple[float, float]], t: float) -> bool:
        return any(start <= t < start + length for start, length in windows)


class PseudoTerminal:
    """A pty whose slave side a pyserial URL can open (raw: no newline translation)."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.name = os.ttyname(self.slave)
        os.set_blocking(self.master, False)

    def write(self, data: bytes) -> None:
        with contextlib.suppress(OSError):  # nobody reading: lost, as on an unplugged cable
            os.write(self.master, data)

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def fileno(self) -> int:
        return self.master

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class SocketEndpoint:
    """A TCP server for one client, the other transport (pyserial URL `socket://host:port`).
    Unplugging drops the client and refuses new ones until the replug."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.name = f"socket://{host}:{self.server.getsockname()[1]}"
        self.client: socket.socket | None = None
        self.accepting = True

    def _client(self) -> socket.socket | None:
        if self.client is None and self.accepting:
            with contextlib.suppress(BlockingIOError, OSError):
                self.client, _ = self.server.accept()
                self.client.setblocking(False)
                self.client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self.client

    def write(self, data: bytes) -> None:
        client = self._client()
        if client is not None:
            with contextlib.suppress(BlockingIOError, OSError):  # a full buffer drops the frame
                client.send(data)

    def read(self) -> bytes:
        client = self._client()
        if client is None:
            return b""
        try:
            data = client.recv(4096)
        except (BlockingIOError, OSError):
            return b""
        if not data:  # the deployer went away
            self.disconnect()
        return data

    def fileno(self) -> int:
        return (self.client or self.server).fileno()

    def disconnect(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def close(self) -> None:
        self.disconnect()
        self.server.close()


class Emulator:
    """The prototype (both boards, the ankle, the foot's sensors) on two links; see the
    module docstring. `run()` plays it in real time; `truth` and `command_log` record it."""

    def __init__(
        self,
        cfg: ProjectConfig,
        hw: HardwareConfig,
        faults: Faults | None = None,
        seed: int = 0,
        link_dir: str | None = None,
        transport: str = "pty",
        frame_rate_hz: float | None = None,
        view: SnapshotSink | None = None,
        rest_s: float = 0.0,
        scenario: ScenarioSet | None = None,
        frame_age_s: float = 0.0,
    ) -> None:
        self.cfg, self.hw = cfg, hw
        self.frame_rate_hz = frame_rate_hz or cfg.integrator.control_rate_hz
        self.views = LiveViews(view, False, hw.view.update_hz)
        self.stance_cfg = cfg.sensing.stance
        self.damper = Damper(cfg.damper, cfg.servo)
        self.faults = faults or Faults()
        self.rng = np.random.default_rng(seed)
        if scenario is None:
            self.batch = AnkleBatch(cfg, 1)
            self.batch.reset(seeds=[seed])
        else:  # the set's subject and walk for this seed
            dynamics = cfg.model_copy(update={"gait": scenario.gait_config(cfg.gait)})
            self.batch = AnkleBatch(dynamics, 1)
            reset_episodes(self.batch, scenario.randomisation, [episode_generator(seed)], np.arange(1),
                           walk=scenario.walk_config)
        self.transport = transport
        endpoint = SocketEndpoint if transport == "socket" else PseudoTerminal
        self.sensor: PseudoTerminal | SocketEndpoint = endpoint()
        self.servo: PseudoTerminal | SocketEndpoint = endpoint()
        self.link_dir = link_dir
        self.sensor_link = self._link("sensor", self.sensor.name)
        self.servo_link = self._link("servo", self.servo.name)
        self.commands = FramedReader()
        self.hellos = FramedReader()  # what the host sends the sensor board (HELLO)
        self.session = False  # the servo board's: a handshake started a count since power-up
        self.pending_base: int | None = None  # the base a WELCOME offered, until a command takes it
        self.handshakes = 0
        self.safe_deg = safe_servo_deg(cfg, hw)  # where the servo firmware starts and times out to
        self.command_deg = self.safe_deg
        self.refused_commands = 0  # duplicated or old seqs: not applied, not acknowledged
        self.seq = 0
        # seq, t_sent, rear, fore, ankle, stride label (envs.walks.STRIDE_LABELS; -1: no walk)
        self.truth: list[tuple[int, float, float, float, float, int]] = []
        self.command_log: list[tuple[float, float, int]] = []  # t_received, angle, sensor seq
        self.last_command_s = -np.inf
        self.timed_out = True
        self.command_timeouts = 0
        self.dropped_frames = 0
        self.late_frames = 0
        session_rng = np.random.default_rng(int(self.rng.integers(2**63)))
        self.walk = WalkModel(cfg, self.batch, session_rng, rest_s)
        # a frame carries the walk as it was this long before it leaves (a board's conversion and
        # read-out; the simavr streamer's frame leaves 8.7 ms after its first conversion ends)
        self.frame_age_s = frame_age_s
        self._history: deque[tuple[float, np.ndarray, tuple[float, float, float, int]]] = deque()
        self.unplugged = False

    def _link(self, kind: str, name: str) -> str:
        """A stable path for a link (a symlink in link_dir), so replug keeps the URL."""
        if self.link_dir is None or self.transport == "socket":
            return name
        os.makedirs(self.link_dir, exist_ok=True)
        path = os.path.join(self.link_dir, kind)
        if os.path.lexists(path):
            os.remove(path)
        os.symlink(name, path)
        return path

    @property
    def _samples(self) -> StrideSamples:
        return self.walk.samples

    @property
    def resting(self) -> bool:
        return self.walk.resting

    def _model_step(self, t_s: float) -> None:
        """One control step of the prototype: the servo board's watchdog, then the walk's step
        under the applied command (or its rest until `rest_s` after the first command)."""
        self._check_command_timeout(t_s)
        since_first = t_s - self.command_log[0][0] if self.command_log else -np.inf
        self.walk.step(self.command_deg, since_first, t_s)

    def _frame(self, t_s: float, fraction: float) -> tuple[bytes, tuple[float, float, float, int]]:
        """The sensor frame at `fraction` (0..1) of the way from this control step to the next,
        and its truth (rear force N, fore force N, ankle deg, stride label), which `run` records
        with the time the frame leaves."""
        values, truth = self._aged(t_s, *self.walk.at(fraction))
        self.seq += 1
        if self.hw.sensor.protocol == "anyskin":
            return encode_anyskin(values), truth
        angle = truth[2] if self.hw.ankle_angle_in_frames else float("nan")
        return encode(PacketType.SENSOR, self.seq, sensor_payload(values, angle, int(t_s * 1e3) + 1)), truth

    def _aged(
        self, t_s: float, values: np.ndarray, truth: tuple[float, float, float, int]
    ) -> tuple[np.ndarray, tuple[float, float, float, int]]:
        """The walk `frame_age_s` before t_s (the oldest kept until it is that old)."""
        if self.frame_age_s <= 0.0:
            return values, truth
        self._history.append((t_s, values, truth))
        while len(self._history) > 1 and self._history[1][0] <= t_s - self.frame_age_s + 1e-9:
            self._history.popleft()
        _, values, truth = self._history[0]
        return values, truth

    def _answer_hellos(self) -> None:
        """The sensor board's side of the handshake: a HELLO is answered with a WELCOME that
        echoes its nonce and gives the seq of the last frame sent (the count goes on)."""
        for packet in self.hellos.feed(self.sensor.read()):
            parsed = parse_welcome(packet.payload) if packet.type == PacketType.HELLO else None
            if parsed is not None:
                self.sensor.write(encode(PacketType.WELCOME, 0, welcome_payload(parsed[0], self.seq)))

    def _servo_hello(self, packet: Packet) -> None:
        """The servo board's side of the handshake (hardware/firmware/servo_receiver): a base
        half a sequence circle from the session's count (any at power-up), offered in a
        WELCOME; the session keeps its count until a command continues the base."""
        parsed = parse_welcome(packet.payload)
        if parsed is None:
            return
        last = self.commands.counters.last_seq.get(PacketType.SERVO, 0)
        far = (last + SEQ_MODULUS // 2) % SEQ_MODULUS
        base = far if self.session else int(self.rng.integers(SEQ_MODULUS))
        self.pending_base = base
        self.servo.write(encode(PacketType.WELCOME, 0, welcome_payload(parsed[0], base)))

    def _command_fresh(self, packet: Packet) -> bool:
        """A command continues the offered base (a new session) or the session's own count."""
        base = self.pending_base
        if base is not None and 0 < (packet.seq - base) % SEQ_MODULUS < SEQ_WINDOW:
            self.commands.resync(PacketType.SERVO, packet.seq)
            self.session, self.pending_base = True, None
            self.handshakes += 1
            return True
        return self.session and packet.fresh

    def _read_commands(self, now_s: float) -> None:
        """The servo firmware's reception (hardware/firmware/servo_receiver): a fresh command is
        clamped to the travel (NaN: the safe angle), applied and acknowledged; a duplicated or
        older one, or any before a handshake, is refused, neither applied nor acknowledged."""
        for packet in self.commands.feed(self.servo.read()):
            if packet.type == PacketType.HELLO:
                self._servo_hello(packet)
            if packet.type != PacketType.SERVO:
                continue
            parsed = parse_servo(packet.payload)
            if parsed is None:
                continue
            if not self._command_fresh(packet):
                self.refused_commands += 1
                continue
            angle, sensor_seq = parsed
            self.command_log.append((now_s, angle, sensor_seq))
            self.last_command_s = now_s
            target = angle if np.isfinite(angle) else self.safe_deg
            self.command_deg = float(np.clip(target, self.hw.servo.min_deg, self.hw.servo.max_deg))
            self.servo.write(encode(PacketType.ACK, packet.seq, ack_payload(packet.seq, self.command_deg)))

    def _unplug(self, now_s: float) -> None:
        plugged = not Faults.within(self.faults.unplugs, now_s)
        if plugged and self.unplugged:
            if isinstance(self.sensor, SocketEndpoint):
                self.sensor.accepting = True
            else:
                self.sensor = PseudoTerminal()
                self.sensor_link = self._link("sensor", self.sensor.name)
            self.unplugged = False
        elif not plugged and not self.unplugged:
            if isinstance(self.sensor, SocketEndpoint):
                self.sensor.accepting = False
                self.sensor.disconnect()
            else:
                self.sensor.close()
            self.unplugged = True

    def _fault_clock_s(self, t_s: float) -> float:
        """Time on the faults' clock: the run's, or since the first command (-inf before it)."""
        if not self.faults.from_first_command:
            return t_s
        return t_s - self.command_log[0][0] if self.command_log else -np.inf

    def run(self, duration_s: float, on_ready: Callable[[], None] | None = None) -> None:
        """Run in real time for duration_s (counted from the first command if the faults say
        so, or from the start if none comes within FIRST_COMMAND_WAIT_S); `on_ready` is called
        once the links exist."""
        gc.collect()  # once, before the clock: the run freezes what is left (loop.steady_heap)
        if on_ready is not None:
            on_ready()
        with steady_heap():  # as the deployer's loop: no collection walks the whole heap
            self._run(duration_s)

    def _run(self, duration_s: float) -> None:
        step_period = 1.0 / self.cfg.integrator.control_rate_hz
        frame_period = 1.0 / self.frame_rate_hz
        t0 = time.perf_counter()
        next_step = next_frame = last_step = t0
        while True:
            now = time.perf_counter()
            t = now - t0
            tf = self._fault_clock_s(t)
            if tf >= duration_s or (tf == -np.inf and t >= duration_s + FIRST_COMMAND_WAIT_S):
                break
            if now >= next_step:
                self._model_step(t)
                last_step = next_step
                next_step += step_period
            if now >= next_frame:
                self.late_frames += now - next_frame > 0.5 * frame_period
                next_frame += frame_period
                self._unplug(tf)
                frame, truth = self._frame(t, min(max((now - last_step) / step_period, 0.0), 1.0))
                if self.faults.garbage_per_s and self.rng.random() < self.faults.garbage_per_s * frame_period:
                    frame = self.rng.bytes(int(self.rng.integers(1, 64))) + frame
                stalled = Faults.within(self.faults.stalls, tf)
                dropped = self.rng.random() < self.faults.drop_fraction
                self.dropped_frames += dropped
                # stamped as it leaves, after this iteration's model step and stride synthesis
                # (2-3 ms at a stride's start), which are the board's business, not latency
                self.truth.append((self.seq, time.perf_counter() - t0, *truth))
                if not (stalled or dropped or self.unplugged):
                    self.sensor.write(frame)
                if not self.unplugged:
                    self._answer_hellos()
            if self.views.due(t):
                self.views.show(self._snapshot(t))
            wait = max(0.0, min(next_step, next_frame) - time.perf_counter())
            ready, _, _ = select.select([self.servo.fileno()], [], [], wait)
            if ready:
                self._read_commands(time.perf_counter() - t0)

    def _check_command_timeout(self, t_s: float) -> None:
        """The servo board's own watchdog: no command for COMMAND_TIMEOUT_S, the safe angle.
        The count is kept (a command replayed after the pause is stale); a restarted host is
        heard through a new handshake."""
        silent = t_s - self.last_command_s > COMMAND_TIMEOUT_S
        if silent and not self.timed_out:
            self.command_timeouts += 1
            self.command_deg = self.safe_deg
        self.timed_out = silent

    def _snapshot(self, t_s: float) -> ViewSnapshot:
        """The emulator's side on the live view: true forces, the command it applies."""
        rear, fore = (self.truth[-1][2], self.truth[-1][3]) if self.truth else (np.nan, np.nan)
        stance = (
            Stance(int(classify(rear_N=rear, fore_N=fore, cfg=self.stance_cfg))).label if self.truth else ""
        )
        return ViewSnapshot(
            source="emulate",
            t_s=t_s,
            force_rear_N=float(rear),
            force_fore_N=float(fore),
            stance=stance,
            servo_deg=self.command_deg,
            valve_deg=float(self.damper.damper_deg_from_servo(self.command_deg)),
            in_safe=self.timed_out,
            rate_hz=self.views.rate.update(self.seq, t_s),
            misses=self.late_frames,
            drops=self.dropped_frames,
            backlog=0,
            watchdog_trips=self.command_timeouts,
        )

    def close(self) -> None:
        self.sensor.close()
        self.servo.close()

    def write_truth(self, path: Path) -> Path:
        """The record as CSVs, each replaced atomically: the true forces per frame (`path`),
        each command as it came back (`path` with suffix .commands.csv, returned) and the
        walk's control steps (.steps.csv)."""

        def write_csv(target: Path, rows: np.ndarray, header: str, fmt: list[str]) -> None:
            text = io.StringIO()
            np.savetxt(text, rows, delimiter=",", comments="", header=header, fmt=fmt)
            write_file(target, text.getvalue())

        truth = np.array(self.truth).reshape(-1, 6)
        header = "seq,t_sent_s,force_rear_N,force_fore_N,ankle_deg,stride_label"
        write_csv(Path(path), truth, header, ["%d", "%.6f", "%.3f", "%.3f", "%.4f", "%d"])
        self.walk.write_steps(Path(path).with_suffix(".steps.csv"))
        commands = Path(path).with_suffix(".commands.csv")
        write_csv(
            commands, np.array(self.command_log).reshape(-1, 3), "t_received_s,servo_deg,sensor_seq",
            ["%.6f", "%.4f", "%d"],
        )
        return commands


def spawn_emulator(
    duration_s: float, link_dir: Path, extra_args: list[str] | None = None, cwd: Path | None = None
) -> tuple[subprocess.Popen, dict]:
    """`ankle emulate` in its own process (so its timing and the deployer's do not share a
    GIL); returns the process and the link names it printed."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ankle.cli",
            "emulate",
            "--duration",
            str(duration_s),
            "--link-dir",
            str(link_dir),
            *(extra_args or []),
        ],
        cwd=cwd,
        stdout=subprocess.PIPE,
        text=True,
    )
    return proc, json.loads(proc.stdout.readline())
