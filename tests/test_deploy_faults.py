"""The deployer under faults a board or a policy can produce: a lost ankle angle, a stuck
channel, a broken controller, a board restart during a stall, a bundle that assumes another
servo, and a log from an earlier run at the same path. Cycles are driven by hand on
in-memory links, so the clock is the test's."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from agents.controllers import Controller, ControllerInput
from agents.project_config import ProjectConfig
from configs.schema import ConfigError
from hardware.cycle_log import CycleLog, tare_record_path
from hardware.deploy import Deployer, check_servo_matches
from hardware.force_models import force_model_dir
from hardware.framed import (
    FramedReader,
    PacketType,
    ack_payload,
    encode,
    parse_welcome,
    sensor_payload,
    welcome_payload,
)
from hardware.hardware_config import HardwareConfig
from hardware.safety import safe_servo_deg
from sensing.pipeline import SensingPipeline

PERIOD_S = 0.01


class MemoryLink:
    """A link whose incoming bytes the test writes and whose outgoing packets it reads."""

    def __init__(self) -> None:
        self.inbox = bytearray()
        self.sent: list[bytes] = []
        self.opens = 1

    def read_available(self) -> bytes:
        data = bytes(self.inbox)
        self.inbox.clear()
        return data

    def write(self, data: bytes) -> bool:
        self.sent.append(data)
        return True

    def fileno(self) -> None:
        return None

    def close(self) -> None:
        pass


class Recording(Controller):
    """Observes the ankle angle (as a policy may) and keeps every reading; a NaN in its input
    poisons its state, as a policy's history would, until reset. `nan_once` makes its next
    answer NaN."""

    name = "recording"

    def __init__(self) -> None:
        self.readings: list[ControllerInput] = []
        self.resets = 0
        self.poisoned = False
        self.nan_once = False

    @property
    def observation_names(self) -> list[str]:
        return ["theta_rad"]

    def reset(self, n_envs: int) -> None:
        self.resets += 1
        self.poisoned = False

    def act(self, reading: ControllerInput) -> np.ndarray:
        self.readings.append(reading)
        self.poisoned |= not np.isfinite(reading.theta_deg).all()
        if self.nan_once:
            self.nan_once, self.poisoned = False, True
        return np.full(1, np.nan if self.poisoned else 20.0)


def deployer(
    cfg: ProjectConfig, tmp_path: Path, controller: Controller, servo: MemoryLink | None = None
) -> tuple[Deployer, MemoryLink]:
    model_dir, _ = force_model_dir(cfg)
    pipeline = SensingPipeline.load(model_dir / "rear", model_dir / "fore", cfg.sensing.stance)
    sensor = MemoryLink()
    log = CycleLog(tmp_path / "log.csv", 1)
    d = Deployer(cfg, HardwareConfig(), controller, pipeline, sensor, servo or MemoryLink(), log)
    d.cycle(0, 0.0)  # the first read of a fresh connection: backlog
    return d, sensor


def frame(seq: int, ankle_deg: float = 5.0, stuck: bool = False, time_ms: int | None = None) -> bytes:
    """A sensor frame; its board time is 10 ms a seq unless given (the board's 100 Hz)."""
    rng = np.random.default_rng(0 if stuck else seq)
    values = np.hstack([np.full((10, 1), 25.0), rng.normal(0.0, 50.0, (10, 3))])
    board_ms = 10 * seq if time_ms is None else time_ms
    return encode(PacketType.SENSOR, seq, sensor_payload(values, ankle_deg, board_ms))


class Clock:
    """Feeds frames and runs one cycle per frame at the loop's period; a frame's board time
    is the cycle's time plus `board_offset_ms` (a board that keeps its own clock)."""

    def __init__(self, d: Deployer, sensor: MemoryLink) -> None:
        self.d, self.sensor, self.k = d, sensor, 0
        self.board_offset_ms = 0

    def cycle(self, data: bytes = b"", wait_s: float = PERIOD_S) -> float:
        self.k += 1
        self.sensor.inbox += data
        self.d.cycle(self.k, self.k * PERIOD_S + wait_s - PERIOD_S, due=True)
        return self.d.guard.last_sent_deg

    def frames(self, seqs: range, **kwargs: object) -> float:
        for seq in seqs:
            sent = self.cycle(frame(seq, time_ms=10 * (self.k + 1) + self.board_offset_ms, **kwargs))
        return sent


def test_a_lost_ankle_angle_holds_the_safe_setting_and_never_reaches_the_controller(quick_cfg, tmp_path):
    controller = Recording()
    d, sensor = deployer(quick_cfg, tmp_path, controller)
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    assert not d.guard.in_safe
    assert clock.cycle(frame(21, ankle_deg=math.nan)) == d.guard.safe_servo_deg and d.guard.in_safe
    assert d.guard.counters.sensing_faults == 1
    seen = [(r.theta_deg, r.theta_dot_deg_s) for r in controller.readings]
    assert np.isfinite(seen).all()  # the bad frame never reached it, nor did a NaN velocity after it
    assert clock.frames(range(22, 30)) != d.guard.safe_servo_deg and not d.guard.in_safe  # control resumes
    assert d.guard.counters.nan_commands == 0


def test_a_non_finite_request_restarts_the_controller_once_and_control_resumes(quick_cfg, tmp_path):
    controller = Recording()
    d, sensor = deployer(quick_cfg, tmp_path, controller)
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    resets = controller.resets
    controller.nan_once = True  # from now on its state answers NaN, until it is reset
    assert clock.cycle(frame(21)) == d.guard.safe_servo_deg and d.guard.in_safe
    for _ in range(3):  # ticks with no frame: the one NaN is not asked again
        clock.cycle()
    assert d.guard.counters.nan_commands == 1 and controller.resets == resets + 1
    assert clock.frames(range(22, 30)) != d.guard.safe_servo_deg and not d.guard.in_safe


def test_stuck_channels_hold_the_safe_setting_until_the_field_moves_again(quick_cfg, tmp_path):
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    clock.frames(range(21, 90), stuck=True)  # the same field in every frame: a frozen chip
    assert d.guard.in_safe and d.guard.counters.sensing_faults > 0
    assert d.guard.counters.watchdog_trips == 0  # frames kept coming: not a stall
    assert clock.frames(range(90, 100)) != d.guard.safe_servo_deg and not d.guard.in_safe


def _welcome_to(link: MemoryLink, seq: int) -> bytes:
    """The board's WELCOME to the last HELLO the host wrote on `link`."""
    hellos = [p for data in link.sent for p in FramedReader().feed(data) if p.type == PacketType.HELLO]
    assert hellos, "the host sent no HELLO"
    nonce, _ = parse_welcome(hellos[-1].payload)
    return encode(PacketType.WELCOME, 0, welcome_payload(nonce, seq))


def test_frames_replayed_after_a_watchdog_trip_never_regain_control(quick_cfg, tmp_path):
    """The issue's attack: after a stall, frames recorded 2-5 s earlier (old seqs, old board
    times) are replayed. The count survives the trip, so none is fresh; frames the board sent
    during the stall and that a buffer releases late (new seqs, old board times) are refused by
    the board-time window. Each costs only itself: the genuine stream then recovers."""
    controller = Recording()
    d, sensor = deployer(quick_cfg, tmp_path, controller)
    clock = Clock(d, sensor)
    recorded = [frame(seq, time_ms=10 * (seq + 1)) for seq in range(1, 501)]  # 5 s of frames
    clock.frames(range(1, 501))
    assert not d.guard.in_safe
    for _ in range(10):  # 100 ms without a frame: the watchdog trips
        clock.cycle()
    assert d.guard.in_safe
    readings = len(controller.readings)
    for old in recorded[200:400]:  # replayed: 2-5 s old
        assert clock.cycle(old) == d.guard.safe_servo_deg
    assert d.guard.in_safe and len(controller.readings) == readings  # none reached the controller
    late = [frame(seq, time_ms=10 * (seq + 1)) for seq in range(501, 511)]  # sent in the stall
    for held in late:  # released now, 2 s after they were sent
        assert clock.cycle(held) == d.guard.safe_servo_deg
    drops = d.sensors.drops()
    assert drops["stale"] + drops["duplicates"] == 200 and drops["time_outside_window"] == 10
    assert len(controller.readings) == readings and d.guard.counters.watchdog_trips == 1
    clock.board_offset_ms = 0
    clock.frames(range(511, 517))  # the genuine stream, on its own clock
    assert not d.guard.in_safe and len(controller.readings) == readings + 6


def test_a_board_that_restarts_during_a_stall_is_followed_only_after_a_handshake(quick_cfg, tmp_path):
    """A restarted board counts from 1 on a new clock: its frames are not fresh (the count
    is kept), so the host asks for a new count (HELLO with a fresh nonce); a WELCOME with any
    other nonce (replayed) changes nothing, the one echoing it starts the new count."""
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(30000, 30020))
    for _ in range(10):  # no frame for 100 ms: the watchdog trips
        clock.cycle()
    sensor.sent.clear()
    clock.board_offset_ms = -10 * (clock.k + 1)  # the new clock starts at 0 ms
    clock.frames(range(1, 6))  # the restarted board's first frames
    assert d.guard.in_safe and d.sensors.frames == 20
    stray = encode(PacketType.WELCOME, 0, welcome_payload(12345, 5))
    clock.cycle(stray)  # a WELCOME to some other HELLO
    assert d.sensors.foreign_welcomes == 1 and d.guard.in_safe
    clock.cycle(_welcome_to(sensor, 5))  # the board's answer: its count goes on after seq 5
    clock.frames(range(6, 12))
    assert not d.guard.in_safe and d.sensors.last_seq == 11
    counters = d.sensors.reader.counters
    assert counters.new_counts == 1 and counters.lost == 0  # a new count, not 30000 frames lost


def test_frames_lost_across_a_stall_are_still_counted(quick_cfg, tmp_path):
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    for _ in range(10):
        clock.cycle()
    clock.frames(range(31, 41))  # the count goes on after 10 frames that never came
    assert not d.guard.in_safe and d.sensors.drops()["lost"] == 10
    assert d.sensors.reader.counters.new_counts == 0


class Board(MemoryLink):
    """A servo board's link that answers HELLO with a WELCOME (base 7000) and acknowledges
    every command while `alive`; `fail_writes` makes every write fail (the port went away)."""

    def __init__(self) -> None:
        super().__init__()
        self.alive, self.fail_writes, self.reader = True, False, FramedReader()
        self.last_error = ""

    def write(self, data: bytes) -> bool:
        if self.fail_writes:
            self.last_error = "[Errno 5] Input/output error"
            return False
        super().write(data)
        for p in self.reader.feed(data):
            if p.type == PacketType.HELLO and self.alive:
                nonce, _ = parse_welcome(p.payload)
                self.inbox += encode(PacketType.WELCOME, 0, welcome_payload(nonce, 7000))
            elif p.type == PacketType.SERVO and self.alive:
                self.inbox += encode(PacketType.ACK, p.seq, ack_payload(p.seq, 0.0))
        return True


def test_commands_follow_the_servo_boards_welcome_and_a_silent_board_is_asked_again(quick_cfg, tmp_path):
    board = Board()
    d, sensor = deployer(quick_cfg, tmp_path, Recording(), servo=board)
    d.servo.handshake(1.0)
    clock = Clock(d, sensor)
    clock.frames(range(1, 11))
    seqs = [p.seq for data in board.sent for p in FramedReader().feed(data) if p.type == PacketType.SERVO]
    assert seqs[-10:] == list(range(7001, 7011))  # after the base the WELCOME gave
    board.alive = False  # the board restarted: no session, no ACKs
    board.sent.clear()
    clock.frames(range(11, 51))  # 400 ms of commands unacknowledged
    hellos = [p for data in board.sent for p in FramedReader().feed(data) if p.type == PacketType.HELLO]
    assert 1 <= len(hellos) <= 2 and d.servo.hellos >= 2  # asked again, at most every ack_timeout_s
    board.inbox += encode(PacketType.WELCOME, 0, welcome_payload(999, 100))  # replayed: ignored
    clock.cycle()
    assert d.servo.foreign_welcomes == 1 and d.servo.handshakes == 1


def test_failed_writes_are_counted_and_the_stop_line_says_what_was_sent(quick_cfg, tmp_path):
    """The issue's case: the servo side died; the last row said `safe setting sent` with its
    sent column 0, and the summary counted no write failure."""
    board = Board()
    d, sensor = deployer(quick_cfg, tmp_path, Recording(), servo=board)
    clock = Clock(d, sensor)
    clock.frames(range(1, 11))
    board.fail_writes = True
    clock.frames(range(11, 16))
    d._stop_safe()
    d.log.close()
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert [r["sent"] for r in rows[-6:]] == ["0"] * 6
    assert rows[-1]["events"].startswith("stop: safe setting NOT sent, 3 of 3 writes failed: [Errno 5]")
    assert d.servo.write_failures == 8 and d.servo.written == 11
    assert "write failures 8" in d.servo.summary()


def test_the_servo_limits_are_the_hardwares_not_the_bundles(quick_cfg):
    hw = HardwareConfig()
    wide = quick_cfg.model_copy(update={"servo": quick_cfg.servo.model_copy(update={"travel_deg": 180.0})})
    with pytest.raises(ConfigError, match=r"servo.travel_deg=180 .* prototype's is 120"):
        check_servo_matches(wide, hw)
    geared = quick_cfg.model_copy(update={"servo": quick_cfg.servo.model_copy(update={"gear_ratio": 1.5})})
    with pytest.raises(ConfigError, match=r"servo.gear_ratio=1.5"):
        check_servo_matches(geared, hw)
    check_servo_matches(quick_cfg, hw)
    assert safe_servo_deg(quick_cfg, hw) == pytest.approx(0.0)  # valve 135 deg: mid travel
    unreachable = HardwareConfig(safety={"safe_damper_deg": 300.0})
    with pytest.raises(ConfigError, match=r"safety.safe_damper_deg=300: valve degrees, 0 to 270"):
        safe_servo_deg(quick_cfg, unreachable)


def test_a_new_log_keeps_the_earlier_runs_log_and_tare_record(tmp_path):
    path = tmp_path / "log.csv"
    first = CycleLog(path, 1)
    first.write(["first run"])
    first.close()
    tare_record_path(path).write_text("{}")
    second = CycleLog(path, 1)
    second.close()
    assert second.previous is not None and second.previous.read_text().splitlines()[1] == "first run"
    assert tare_record_path(second.previous).read_text() == "{}" and not tare_record_path(path).exists()
    assert path.read_text().splitlines()[0].startswith("time_s,cycle")


def test_the_emulated_servo_board_behaves_as_its_firmware(quick_cfg):
    """hardware/firmware/servo_receiver: it starts at the safe angle and applies nothing until
    a handshake; then it applies and acknowledges commands that continue its count only (a
    replay neither moves the servo nor counts as a sign of life); 100 ms without one takes it
    to the safe angle with the count kept, so a command replayed after the pause is refused
    and the genuine host's next one applied; a restarted host is heard after its handshake."""
    import os

    from hardware.emulator import Emulator
    from hardware.framed import hello_payload, servo_payload

    emulator = Emulator(quick_cfg, HardwareConfig())
    host = os.open(emulator.servo.name, os.O_RDWR | os.O_NOCTTY)
    os.set_blocking(host, False)
    replies = FramedReader()

    def exchange(data: bytes, t_s: float) -> list:
        os.write(host, data)
        emulator._read_commands(t_s)
        try:
            return replies.feed(os.read(host, 4096))
        except BlockingIOError:
            return []

    def command(seq: int, angle_deg: float, t_s: float) -> int:
        """Send one command, let the board read it; the number of ACKs that came back."""
        got = exchange(encode(PacketType.SERVO, seq, servo_payload(angle_deg)), t_s)
        return sum(p.type == PacketType.ACK for p in got)

    def handshake(nonce: int, t_s: float) -> int:
        (welcome,) = exchange(encode(PacketType.HELLO, 0, hello_payload(nonce)), t_s)
        assert welcome.type == PacketType.WELCOME and parse_welcome(welcome.payload)[0] == nonce
        return parse_welcome(welcome.payload)[1]

    try:
        safe = safe_servo_deg(quick_cfg, HardwareConfig())
        assert emulator.command_deg == safe
        assert command(1, 30.0, 0.0) == 0 and emulator.command_deg == safe  # no session yet
        b = handshake(77, 0.0)
        assert command(b + 5, 30.0, 0.00) == 1 and emulator.command_deg == 30.0
        assert command(b + 5, -40.0, 0.01) == 0 and command(b + 4, -40.0, 0.02) == 0  # a duplicate, a replay
        assert emulator.command_deg == 30.0 and emulator.refused_commands == 3
        assert command(b + 6, 999.0, 0.03) == 1 and emulator.command_deg == quick_cfg.servo.max_deg  # clamped
        assert command(b + 7, math.nan, 0.04) == 1 and emulator.command_deg == safe
        assert command(b + 8, 20.0, 0.05) == 1
        emulator._check_command_timeout(0.06)  # each model step checks: commanded, not silent
        emulator._check_command_timeout(0.16)  # 110 ms of silence
        assert emulator.command_deg == safe and emulator.command_timeouts == 1
        assert command(b + 8 - 2000, 50.0, 0.17) == 0 and emulator.command_deg == safe  # the replay
        assert command(b + 9, 10.0, 0.18) == 1 and emulator.command_deg == 10.0  # the genuine host's next
        handshake(4242, 0.19)  # a replayed HELLO: the session goes on
        assert command(b + 10, 12.0, 0.20) == 1
        new = handshake(99, 0.3)  # a restarted host
        assert command(1, -10.0, 0.31) == 0  # its count from 1: not the board's
        assert command(new + 1, -10.0, 0.32) == 1 and emulator.command_deg == -10.0
        assert command(b + 11, 5.0, 0.33) == 0  # the old session's next: stale now
    finally:
        os.close(host)
        emulator.close()


def test_a_sensing_fault_keeps_duplicates_and_replays_out(quick_cfg, tmp_path):
    """Frames keep coming through a fault: the link is not silent, so the sequence is not
    forgotten, and a duplicated or replayed frame is still not fresh."""
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    clock.frames(range(21, 90), stuck=True)  # a fault far longer than the watchdog's 50 ms
    assert d.guard.in_safe
    clock.cycle(frame(89, time_ms=10 * clock.k) + frame(5))  # a duplicate and a replay
    counters = d.sensors.reader.counters
    assert counters.duplicates == 1 and counters.stale == 1 and counters.new_counts == 0
    clock.frames(range(90, 92))
    assert d.sensors.drops()["lost"] == 0


def test_the_stop_row_is_logged_and_the_review_counts_cycles_only(quick_cfg, tmp_path):
    from hardware.review import review

    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    d._stop_safe()
    d.log.close()
    rows = (tmp_path / "log.csv").read_text().splitlines()
    assert "stop: safe setting sent" in rows[-1]
    text = review(tmp_path / "log.csv", tmp_path / "review")
    assert f"cycles in the safe setting: {d.guard.counters.cycles_in_safe};" in text


def test_sigterm_during_the_tare_stops_with_its_own_name():
    import os
    import signal

    from hardware.deploy import sigterm_interrupts
    from hardware.loop import ControlLoop

    loop = ControlLoop(100.0)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), sigterm_interrupts(loop):
        os.kill(os.getpid(), signal.SIGTERM)
    loop.stop("SIGINT")  # what the deployer's KeyboardInterrupt handler then says
    assert loop.stop_reason == "SIGTERM" and signal.getsignal(signal.SIGTERM) is before


@pytest.mark.parametrize("failure", ["deployer", "servo port", "log"])
def test_whatever_open_deployer_opened_is_closed_when_a_later_step_fails(
    quick_cfg, tmp_path, monkeypatch, failure
):
    """Links and the log have one owner, `open_deployer`: a deployer whose construction
    raises, a servo port that does not open, or a log that cannot be written leaves no port,
    helper thread or file open (issue 28: the deployer used to close only in its run)."""
    import hardware.deploy as deploy
    from hardware.link import LinkError, SerialLink

    opened: list[SerialLink] = []
    closed: list[object] = []
    enter = SerialLink.__enter__
    monkeypatch.setattr(SerialLink, "__enter__", lambda self: opened.append(self) or enter(self))
    close_log = CycleLog.close
    monkeypatch.setattr(CycleLog, "close", lambda self: closed.append(self) or close_log(self))
    servo_url, log = "loop://", tmp_path / "log.csv"
    expected: type[BaseException] = RuntimeError
    if failure == "deployer":

        def explode(*args: object, **kwargs: object) -> None:
            raise RuntimeError("injected")

        monkeypatch.setattr(deploy.Deployer, "__init__", explode)
    elif failure == "servo port":
        servo_url, expected = str(tmp_path / "no-such-board"), LinkError
    else:
        (tmp_path / "taken").write_text("")  # a file where the log's folder should be
        log, expected = tmp_path / "taken" / "log.csv", FileExistsError
    hw = HardwareConfig(link={"connect_timeout_s": 0.0})
    opening = deploy.open_deployer(quick_cfg, hw, "rule-based", "loop://", servo_url, log)
    with pytest.raises(expected), opening:
        pass
    assert opened and all(link.port is None and not link._worker.thread.is_alive() for link in opened)
    assert len(closed) == (failure == "deployer")  # the log, when it was opened
    assert all(c.file.closed for c in closed)


def test_the_board_clock_follows_drift_and_nothing_refused_moves_it():
    """A board clock 0.5 % slow (an Uno's resonator) over 60 s at 100 Hz with 0-8 ms of read
    jitter is followed; a frame delayed past the window, one dated in the future (a packet that
    passed the CRC by chance) and one from the past are refused and change nothing."""
    from hardware.board_clock import BoardClock

    clock = BoardClock(window_s=0.05)
    rng = np.random.default_rng(3)
    board_ms = [round(10 * k * 0.995) for k in range(6000)]
    host_s = [0.01 * k + rng.uniform(0.0, 0.008) for k in range(6000)]
    assert all(clock.fresh(b, h) for b, h in zip(board_ms, host_s))
    state = (clock.offset_s, clock.board_s, clock.last_ms)
    assert not clock.fresh(board_ms[-1] + 10, host_s[-1] + 0.01 + 0.2)  # 200 ms late
    assert not clock.fresh(board_ms[-1] + 3_600_000, host_s[-1] + 0.01)  # an hour ahead
    assert not clock.fresh(board_ms[-1] - 2000, host_s[-1] + 0.01)  # 2 s old
    assert (clock.offset_s, clock.board_s, clock.last_ms) == state
    assert (clock.outside, clock.behind) == (2, 1)
    assert clock.fresh(board_ms[-1] + 10, host_s[-1] + 0.012)  # the stream goes on


def test_a_log_or_a_view_whose_constructor_fails_leaves_nothing_open(tmp_path, monkeypatch):
    """The log's header write failing closes its file; the view's thread failing to start
    closes its listening socket: a constructor that raises owns nothing afterwards."""
    import csv as csv_module
    import threading

    from hardware.hardware_config import ViewConfig
    from hardware.web_view import WebView

    opened: list = []
    real_open = Path.open
    def spy_open(self: Path, *args: object, **kwargs: object) -> object:
        opened.append(real_open(self, *args, **kwargs))
        return opened[-1]

    monkeypatch.setattr(Path, "open", spy_open)

    class Failing:
        def writerow(self, row: object) -> None:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(csv_module, "writer", lambda f: Failing())
    with pytest.raises(OSError, match="No space left"):
        CycleLog(tmp_path / "log.csv", 1)
    assert len(opened) == 1 and opened[0].closed
    sockets: list = []
    real_init = WebView.__init__

    def start(self: threading.Thread) -> None:
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(threading.Thread, "start", start)
    monkeypatch.setattr(WebView, "__init__", lambda self, cfg: sockets.append(self) or real_init(self, cfg))
    with pytest.raises(RuntimeError, match="new thread"):
        WebView(ViewConfig(port=0))
    assert sockets[0].server.socket.fileno() == -1  # closed


def test_a_servo_board_that_never_answers_the_handshake_stops_the_deploy_naming_the_port(quick_cfg, tmp_path):
    from hardware.link import LinkError

    model_dir, _ = force_model_dir(quick_cfg)
    pipeline = SensingPipeline.load(model_dir / "rear", model_dir / "fore", quick_cfg.sensing.stance)
    silent = MemoryLink()
    silent.role, silent.url, silent.last_error = "--servo-port", "/dev/ttyACM1", ""
    hw = HardwareConfig(link={"handshake_timeout_s": 0.25})
    with CycleLog(tmp_path / "log.csv", 1) as log:
        d = Deployer(quick_cfg, hw, Recording(), pipeline, MemoryLink(), silent, log)
        with pytest.raises(LinkError, match=r"--servo-port /dev/ttyACM1: the servo board did not answer"):
            d.run(1.0)
    hellos = [p for data in silent.sent for p in FramedReader().feed(data) if p.type == PacketType.HELLO]
    assert 2 <= len(hellos) <= 4  # every 100 ms for 0.25 s
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert rows[-1]["events"].startswith("stop: safe setting sent")  # still the stop row, whatever happened
