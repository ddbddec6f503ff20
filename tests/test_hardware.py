"""Hardware side: safety layer, event-driven loop, serial links, the deployer's cycle, the
command line's refusals, and deployment end to end against the emulator (stall, unplug and
garbage injected; ptys and TCP sockets; sensor frames at 100 Hz and 1 kHz)."""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents.project_config import load_config
from ankle.bench_deploy import deploy_on_emulator, latencies_ms
from ankle.cli import main
from configs.schema import ConfigError
from hardware.deploy import open_deployer
from hardware.emulator import PseudoTerminal
from hardware.framed import FramedReader, PacketType, encode, parse_servo, sensor_payload
from hardware.hardware_config import HardwareConfig, LinkConfig, SafetyConfig, load_hardware
from hardware.link import LinkError, SerialLink, check_url, is_board_device
from hardware.loop import ControlLoop
from hardware.review import TRUTH_COLUMNS, event_counts, force_error_by_stride, read_truth, review
from hardware.safety import SafetyGuard
from tests.conftest import QUICK_FORCE_MODEL, pty_deployer

WATCHDOG_S, PERIOD_S = 0.05, 0.01
# Scheduling allowance for timing bounds measured on this shared 2-core machine: a process that
# the kernel wakes may wait for a CPU behind the other jobs (load average 15-22 while these
# tests were written; the worst gap between two cycles seen then was 47 ms). The logical bound
# (no cycle after the watchdog's expiry sends anything but the safe setting) is checked without it.
SCHEDULING_ALLOWANCE_S = 0.04


def guard() -> SafetyGuard:
    return SafetyGuard(SafetyConfig(), -60.0, 60.0, safe_servo_deg=0.0, loop_period_s=PERIOD_S)


# ---- safety ------------------------------------------------------------------------------


def test_safety_guards_nan_clamps_rate_limits_and_trips_the_watchdog():
    g = guard()
    for k in range(6):  # a healthy stream first
        g.frame_arrived(0.01 * k)
        g.command(0.0, 0.01 * k)
    assert not g.in_safe
    assert g.command(40.0, 0.06) == pytest.approx(4.0)  # 400 deg/s x 10 ms
    assert g.take_events()[-1].startswith("rate limited")
    g.frame_arrived(0.07)
    assert g.command(500.0, 0.07) == pytest.approx(8.0) and g.counters.clamped == 1
    g.frame_arrived(0.08)
    assert g.command(float("nan"), 0.08) == 0.0 and g.counters.nan_commands == 1
    assert g.in_safe  # a broken controller: safe until a healthy run, not just this cycle
    for k in range(5):
        g.frame_arrived(0.09 + 0.01 * k)
        g.command(0.0, 0.09 + 0.01 * k)
    assert not g.in_safe and g.counters.watchdog_trips == 0  # no stall so far
    g.frame_arrived(0.14)
    g.command(10.0, 0.14)
    assert g.command(10.0, 0.14 + 0.049) != 0.0  # within the watchdog time: still controlling
    assert g.command(10.0, 0.14 + 0.051) == 0.0 and g.in_safe and g.counters.watchdog_trips == 1
    for k in range(4):
        g.frame_arrived(0.2 + 0.01 * k)
        assert g.command(10.0, 0.2 + 0.01 * k) == 0.0  # holds until 5 healthy frames
    g.frame_arrived(0.25)
    assert g.command(10.0, 0.25) == pytest.approx(4.0) and not g.in_safe


def test_rate_limit_follows_the_time_between_commands_when_frames_come_faster():
    g = guard()
    for k in range(6):
        g.frame_arrived(0.001 * k)
        g.command(0.0, 0.001 * k)
    sent = [g.command(60.0, 0.006 + 0.001 * k) for k in range(5)]  # 1 kHz cycles
    assert np.diff([0.0, *sent]) == pytest.approx([0.4] * 5)  # 400 deg/s x 1 ms each
    assert g.counters.rate_limited == 5
    assert g.command(60.0, 10.0) == 0.0  # a long silence: the watchdog, not a 10 s step


def test_infinite_watchdog_or_rate_limit_is_refused():
    for override in ("safety.watchdog_s=.inf", "safety.max_rate_deg_per_s=.inf", "sensor.max_field_uT=.inf"):
        with pytest.raises(ConfigError, match="finite"):
            load_hardware(overrides=[override])
    with pytest.raises(ConfigError, match="range"):
        load_hardware(overrides=["sensor.temperature_range_degC=[200,-200]"])


@pytest.mark.parametrize(
    ("override", "words"),
    [
        # 50 ms meant: a 50 s watchdog would hold the last command through any stall
        ("safety.watchdog_s=50", ["safety.watchdog_s=50", "0 < watchdog_s <= 0.5"]),
        ("safety.max_rate_deg_per_s=1e300", ["max_rate_deg_per_s", "<= 10000"]),
        ("safety.max_rate_deg_per_s=900", ["max_rate_deg_per_s=900", "<= 400", "servo.slew_deg_per_s"]),
        ("link.write_timeout_s=1e300", ["link.write_timeout_s", "0 < write_timeout_s <= 0.5"]),
        ("link.write_timeout_s=0.2", ["link.write_timeout_s=0.2", "at most safety.watchdog_s=0.05"]),
        ("link.read_timeout_s=0.3", ["link.read_timeout_s=0.3", "at most safety.watchdog_s"]),
        ("safety.healthy_frames_to_recover=0", ["1 <= healthy_frames_to_recover <= 100"]),
        ("safety.safe_damper_deg=1e6", ["safety.safe_damper_deg", "<= 360"]),
        ("sensor.max_field_uT=5e6", ["sensor.max_field_uT", "<= 50000"]),
        ("sensor.temperature_range_degC=[-60,130]", ["temperature_range_degC", "[-40.0, 125.0]"]),
        ("link.reconnect_interval_s=1e9", ["link.reconnect_interval_s", "<= 60"]),
        ("log_flush_every=1000000", ["log_flush_every", "<= 1000"]),
    ],
)
def test_a_safety_field_out_of_its_physical_range_is_refused_naming_field_value_and_range(override, words):
    with pytest.raises(ConfigError) as err:
        load_hardware(overrides=[override])
    message = str(err.value)
    assert "\n" not in message
    for w in words:
        assert w in message, message


def test_a_unit_slip_in_the_watchdog_stops_a_deploy_with_exit_2(capsys):
    ports = ["--sensor-port", "loop://", "--servo-port", "loop://"]
    err = _one_line_error(capsys, ["deploy", "--hw-set", "safety.watchdog_s=50", *ports])
    assert "safety.watchdog_s=50" in err and "<= 0.5" in err


# ---- the loop -------------------------------------------------------------------------------


def test_loop_stops_cleanly_on_sigterm_and_restores_handlers():
    loop = ControlLoop(200.0)
    before = signal.getsignal(signal.SIGTERM)
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()
    stats = loop.run(lambda k, t, due: due)  # no descriptor: a cycle per tick
    assert loop.stop_reason == "SIGTERM" and 40 <= stats.cycles <= 70
    assert stats.tick_cycles == stats.cycles and stats.frame_cycles == 0
    assert signal.getsignal(signal.SIGTERM) is before


def test_loop_runs_a_cycle_when_bytes_arrive_not_at_the_tick():
    """A 10 ms tick, bytes written every 3.7 ms from another thread: each write gets its own
    cycle within a fraction of the tick, and the watchdog deadline wakes the loop early."""
    read_fd, write_fd = os.pipe()
    os.set_blocking(read_fd, False)
    written: list[float] = []
    woke: list[float] = []
    loop = ControlLoop(100.0, duration_s=0.6)

    def writer() -> None:
        time.sleep(0.05)
        for _ in range(100):
            written.append(loop.now_s())
            os.write(write_fd, b"x")
            time.sleep(0.0037)

    def step(k: int, now_s: float, due: bool) -> bool:
        try:
            got = os.read(read_fd, 100)
        except BlockingIOError:
            got = b""
        if got:
            woke.append(now_s)
        return bool(got) or due

    threading.Thread(target=writer, daemon=True).start()
    stats = loop.run(step, fileno=lambda: read_fd)
    os.close(read_fd)
    os.close(write_fd)
    assert stats.frame_cycles >= 80  # woken by the bytes, not by the 100 Hz tick
    delays = [min(w - t for w in woke if w >= t) for t in written[:80]]
    assert np.median(delays) < 0.002  # a tick-driven loop would average 5 ms

    early = ControlLoop(10.0, duration_s=0.35)  # a 100 ms tick, a deadline every 30 ms
    starts: list[float] = []
    early.run(lambda k, t, due: starts.append(t) or due, wake_by=lambda: (len(starts) + 1) * 0.03)
    assert len(starts) >= 10


def test_realtime_priority_is_applied_and_restored_or_refused_in_a_line():
    from hardware.loop import realtime

    before = os.sched_getscheduler(0)
    with realtime(0) as note:
        assert note == "" and os.sched_getscheduler(0) == before
    with realtime(5) as note:
        if "not applied" not in note:  # permitted (root or CAP_SYS_NICE)
            assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 5
    assert os.sched_getscheduler(0) == before


# ---- links ----------------------------------------------------------------------------------


def test_link_over_loop_url_and_a_missing_device_never_raise():
    link = SerialLink("loop://", 115200, LinkConfig())
    link.connect()
    assert link.write(b"abc") and link.read_available() == b"abc"
    missing = SerialLink("/dev/does-not-exist", 115200, LinkConfig(reconnect_interval_s=0.01))
    assert not missing.connected and missing.read_available() == b"" and not missing.write(b"x")
    with pytest.raises(LinkError, match="/dev/does-not-exist: cannot open.*No such file"):
        missing.connect(0.05)
    for bad in ("bogus://x", "socket://127.0.0.1", "socket://127.0.0.1:notaport", "socket://:80", ""):
        with pytest.raises(ValueError, match="port"):
            check_url(bad, "--sensor-port")
    check_url("/dev/ttyACM0")
    check_url("socket://127.0.0.1:9")


def test_a_lost_socket_is_closed_and_reopened_off_the_loop_thread():
    """pyserial's socket close() sleeps 300 ms: the read that notices the loss must not."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    link = SerialLink(f"socket://127.0.0.1:{port}", 115200, LinkConfig(reconnect_interval_s=0.05))
    link.connect(2.0)
    client, _ = server.accept()
    client.sendall(b"hello")
    deadline = time.monotonic() + 1.0
    got = b""
    while got != b"hello" and time.monotonic() < deadline:
        got += link.read_available()
    assert got == b"hello"
    client.close()  # unplugged
    deadline = time.monotonic() + 1.0
    while link.disconnects == 0 and time.monotonic() < deadline:
        assert link.read_available() == b""  # never blocks on the unplugged port: nothing to read
    assert link.disconnects == 1
    server.setblocking(False)
    again = None
    deadline = time.monotonic() + 2.0
    while (again is None or not link.connected) and time.monotonic() < deadline:
        link.read_available()  # asks the helper thread to reopen, every reconnect_interval_s
        try:
            again, _ = server.accept()
        except BlockingIOError:
            time.sleep(0.005)
    assert again is not None and link.connected and link.opens == 2
    link.close()
    assert not link.connected
    again.close()
    server.close()


# ---- the deployer's cycle -------------------------------------------------------------------


class Exploding:
    """A controller that raises: the deployer's exception branch must take over."""

    observation_names: list[str] = []
    last_observation = None

    def __init__(self) -> None:
        self.armed = False

    def reset(self, n_envs: int) -> None:
        pass

    def act(self, reading):  # noqa: ANN001, ANN201
        if self.armed:
            raise RuntimeError("controller exploded")
        return np.full(reading.time_s.shape, 30.0)


def wait_until(condition, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.0005)


def _frame(seq: int) -> bytes:
    values = np.hstack([np.full((10, 1), 25.0), np.random.default_rng(seq).normal(0.0, 50.0, (10, 3))])
    return encode(PacketType.SENSOR, seq, sensor_payload(values, 1.0, 10 * seq))  # board time: 100 Hz


def test_backlog_at_start_and_replayed_frames_are_not_fresh():
    """What waited in the port before the first read is backlog (not drops, not acted on); a
    duplicated or replayed frame is not fresh (it can neither steer nor feed the watchdog)."""
    from hardware.sensor_stream import SensorStream

    board = PseudoTerminal()
    link = SerialLink(board.name, 115200, LinkConfig())
    link.connect()
    stream = SensorStream(link, HardwareConfig().sensor)

    def send(*seqs: int) -> list:
        data = b"".join(_frame(seq) for seq in seqs)
        board.write(data)
        wait_until(lambda: link.port.in_waiting >= len(data))
        return stream.poll(0.01 * seqs[-1])  # read as the last one came

    assert send(1, 2, 3, 4, 5) == [] and stream.backlog_frames == 5
    assert len(send(6)) == 1 and stream.last_seq == 6
    assert send(6, 4) == []  # a duplicate and a replay
    assert len(send(9)) == 1  # 7 and 8 lost
    drops = stream.drops()
    assert drops["duplicates"] == 1 and drops["stale"] == 1 and drops["lost"] == 2
    assert stream.frames == 2 and not stream.startup_drops()
    link.close()
    board.close()


def test_an_exception_in_a_cycle_sends_the_safe_setting(quick_cfg, tmp_path):
    hw = HardwareConfig(view={"update_hz": 100.0})  # a view update every cycle
    controller = Exploding()
    shown: list = []  # what a live view is handed (anything with publish())

    class Sink:
        def publish(self, snapshot) -> None:
            shown.append(snapshot)

    commands = FramedReader()
    with pty_deployer(quick_cfg, hw, controller, tmp_path / "log.csv", view=Sink()) as (d, sensor, servo, _):

        def cycle(k: int, t: float) -> float:
            sensor.write(_frame(k + 1))
            wait_until(lambda: d.sensors.link.port.in_waiting > 0)
            assert d.cycle(k, t, due=True)
            packets: list = []
            wait_until(
                lambda: (
                    packets.extend(p for p in commands.feed(servo.read()) if p.type == PacketType.SERVO)
                    or packets
                )
            )
            return parse_servo(packets[-1].payload)[0]

        d.cycle(0, 0.0)  # the backlog read after opening
        for k in range(1, 8):  # healthy frames: control resumes, the request moves the servo
            last = cycle(k, 0.01 * k)
        assert not d.guard.in_safe and last != d.guard.safe_servo_deg
        controller.armed = True
        command = cycle(8, 0.08)
        assert command == d.guard.safe_servo_deg and d.guard.in_safe
        assert d.guard.counters.exceptions == 1
        assert shown[-1].in_safe and shown[-1].servo_deg == d.guard.safe_servo_deg  # the view says so at once
        assert not shown[-2].in_safe and math.isfinite(shown[-1].force_rear_N)  # last fresh frame's forces
    with (tmp_path / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert "fault: RuntimeError: controller exploded" in rows[-1]["events"]
    assert float(rows[-1]["command_servo_deg"]) == d.guard.safe_servo_deg


# ---- the command line -----------------------------------------------------------------------


def _one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_a_policy_deploys_on_its_bundles_own_configuration_unless_one_is_given(tmp_path):
    """The observation, action and sensing a policy was trained with live in its bundle's
    config.yaml; a deploy that was not given --config uses that one, not the paper's."""
    from agents.atomic_dir import MARKER, SWAPPING
    from ankle.hardware_commands import deploy_config_path

    bundle = tmp_path / "best"
    bundle.mkdir()
    assert deploy_config_path(None, f"policy:{bundle}") == Path("configs/paper.yaml")  # none recorded
    (bundle / "config.yaml").write_text("{}\n")
    assert deploy_config_path(None, f"policy:{bundle}") == bundle / "config.yaml"
    assert deploy_config_path(tmp_path / "mine.yaml", f"policy:{bundle}") == tmp_path / "mine.yaml"
    assert deploy_config_path(None, "feedforward:sensed") == Path("configs/paper.yaml")
    (bundle / MARKER).write_text('{"step": 100}')
    newer = tmp_path / "best.tmp"
    newer.mkdir()
    (newer / MARKER).write_text('{"step": 200, "swap": "s1"}')
    (newer / "config.yaml").write_text("{}\n")
    assert deploy_config_path(None, f"policy:{bundle}") == bundle / "config.yaml"  # the swap never began
    (bundle / SWAPPING).write_text("s1")  # a kill between the swap's two renames
    bundle.rename(tmp_path / "best.old")
    assert deploy_config_path(None, f"policy:{bundle}") == newer / "config.yaml"  # as load_bundle reads
    with pytest.raises(ConfigError, match="names no bundle directory"):
        deploy_config_path(None, "policy:")


def test_deploy_refuses_what_cannot_run_on_the_prototype(capsys):
    ports = ["--sensor-port", "loop://", "--servo-port", "loop://"]
    assert "oracle" in _one_line_error(capsys, ["deploy", "--controller", "oracle", *ports])
    assert "feedforward:sensed" in _one_line_error(capsys, ["deploy", "--controller", "feedforward", *ports])
    assert "--duration -1" in _one_line_error(capsys, ["deploy", "--duration", "-1", *ports])
    assert "bogus" in _one_line_error(
        capsys, ["deploy", "--sensor-port", "bogus://x", "--servo-port", "loop://"]
    )
    inf = _one_line_error(capsys, ["deploy", "--hw-set", "safety.watchdog_s=.inf", *ports])
    assert "safety.watchdog_s" in inf and "finite" in inf and "with --hw-set" in inf
    assert "--rest-s -1" in _one_line_error(capsys, ["emulate", "--rest-s", "-1"])
    assert "--drop-fraction 2" in _one_line_error(capsys, ["emulate", "--drop-fraction", "2"])


def test_a_safe_setting_outside_the_valve_range_is_refused(paper_cfg, tmp_path):
    hw = HardwareConfig(safety={"safe_damper_deg": 300.0})
    deploy = open_deployer(paper_cfg, hw, "rule-based", "loop://", "loop://", tmp_path / "log.csv")
    with pytest.raises(ConfigError, match="safe_damper_deg=300.*adjustment_max_deg=270"), deploy:
        pass


def test_deploy_names_a_port_that_cannot_be_opened(capsys, quick_cfg, tmp_path):
    quick = [a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]
    for url, error in (("socket://127.0.0.1:1", "refused"), (str(tmp_path / "ttyACM0"), "No such file")):
        t = time.monotonic()
        err = _one_line_error(
            capsys,
            [
                "deploy",
                *quick,
                "--hw-set",
                "link.connect_timeout_s=0.2",
                "--sensor-port",
                url,
                "--servo-port",
                url,
            ],
        )
        assert url in err and error in err and "gave up after 0.2 s" in err
        assert time.monotonic() - t < 5


def test_deploy_without_force_models_names_how_to_make_them(capsys, tmp_path):
    err = _one_line_error(
        capsys,
        [
            "deploy",
            "--force-models",
            str(tmp_path / "none"),
            "--sensor-port",
            "loop://",
            "--servo-port",
            "loop://",
        ],
    )
    assert "ankle emulate --make-force-models" in err and "ankle sensing train" in err


def test_a_deploy_says_which_force_models_it_reads_and_warns_of_the_simulated_foots(quick_cfg, tmp_path):
    """A real foot deployed without --force-models would read the simulated foot's models:
    the deployer names the models it loaded and says when they are the simulated foot's, and
    refuses them on a board's serial device (the emulator's links are pseudo-terminals)."""
    from hardware.force_models import SIMULATED_FOOT, force_model_dir

    simulated, source = force_model_dir(quick_cfg)
    assert source == SIMULATED_FOOT
    assert force_model_dir(quick_cfg, simulated) == (simulated, "--force-models")
    log = tmp_path / "l.csv"
    with open_deployer(quick_cfg, HardwareConfig(), "rule-based", "loop://", "loop://", log) as deployer:
        assert deployer.force_models_note.startswith(f"force models: {simulated} (the simulated foot's")
        assert "a real foot needs --force-models" in deployer.force_models_note
    assert deployer.sensors.link.port is None and deployer.servo.link.port is None  # closed by their opener
    board = open_deployer(quick_cfg, HardwareConfig(), "rule-based", "/dev/ttyACM0", "/dev/ttyACM1", log)
    with pytest.raises(ConfigError, match="/dev/ttyACM0 is a board, and the only force models found"), board:
        pass
    pty = PseudoTerminal()
    try:
        assert not is_board_device(pty.name) and not is_board_device("loop://")  # the emulator's kinds
        assert is_board_device("/dev/ttyUSB0") and not is_board_device("socket://127.0.0.1:9")
    finally:
        pty.close()


def test_forces_are_matched_to_the_truth_by_frame_and_split_at_true_heel_strikes(tmp_path):
    """Each logged estimate meets the truth of the frame it read, across the 16-bit seq's wrap;
    strides start where the true total force leaves zero; a failed cycle (no estimate) is left
    out; another run's truth (frames stamped at other times), a stream without time stamps and
    a file that is not a truth CSV are refused."""
    loaded = np.tile(np.r_[np.zeros(4), np.full(6, 300.0)], 3)  # 3 strides of 10 frames
    seq = 65_520 + np.arange(1, loaded.size + 1)  # the log's seqs wrap at 65 536
    sent_s = 0.01 * np.arange(1, loaded.size + 1)
    truth = np.column_stack([seq, sent_s, loaded, 0.5 * loaded, np.zeros(seq.size)])

    def row(q: int, t_s: float, rear: str, fore: str) -> dict[str, str]:
        ms = f"{1e3 * t_s + 1:.0f}"
        return {"frame_seq": str(q % 65_536), "frame_time_ms": ms, "force_rear_N": rear, "force_fore_N": fore}

    rows = [row(q, t, f"{f + 3:.1f}", f"{0.5 * f:.1f}") for q, t, f in zip(seq[1:], sent_s[1:], loaded[1:])]
    rows.insert(5, row(seq[6], sent_s[6], "", ""))  # a failed cycle: its frame, no estimate
    rows.append({"frame_seq": "", "frame_time_ms": "", "force_rear_N": "", "force_fore_N": ""})  # a tick
    m = force_error_by_stride(rows, truth)
    assert np.allclose(m["estimate_N"] - m["true_N"], [3.0, 0.0]) and len(m["true_N"]) == 29
    assert list(m["stride"]) == [0] * 3 + [1] * 10 + [2] * 10 + [3] * 6
    a_lap_later = truth.copy()
    a_lap_later[:, 0] += 65_536  # the emulator had sent a whole lap before this deploy began
    assert np.array_equal(force_error_by_stride(rows, a_lap_later)["true_N"], m["true_N"])
    shifted = truth.copy()
    shifted[:, 1] += 1.0
    with pytest.raises(ValueError, match="another run's truth"):
        force_error_by_stride(rows, shifted)
    unstamped = [{**r, "frame_time_ms": ""} for r in rows]
    with pytest.raises(ValueError, match="needs the framed protocol"):
        force_error_by_stride(unstamped, truth)
    bad = tmp_path / "t.csv"
    bad.write_text("seq,force\n1,2\n")
    with pytest.raises(ValueError, match="header 'seq,force', expected seq,t_sent_s"):
        read_truth(bad)


def test_review_refuses_a_log_with_missing_columns(capsys, tmp_path):
    log = tmp_path / "log.csv"
    log.write_text("time_s,force_rear_N\n0.0,1.0\n0.01,2.0\n")
    err = _one_line_error(capsys, ["review", str(log), "--out", str(tmp_path / "r")])
    assert "missing columns" in err and "command_servo_deg" in err


def test_help_texts_show_defaults(capsys):
    for argv, needles in (
        (["review", "--help"], ["the cycle log CSV", "(default: runs/review)", "TensorBoard"]),
        (["emulate", "--help"], ["seed of the subject", "(default: 0)", "(created"]),
        (["deploy", "--help"], ["servo degrees -60..60", "(default: feedforward:sensed)"]),
    ):
        with pytest.raises(SystemExit):
            main(argv)
        out = " ".join(capsys.readouterr().out.split())
        for needle in needles:
            assert needle in out, (argv, needle)


@pytest.mark.slow
def test_emulate_creates_its_link_dir_and_writes_plain_truth_csvs(tmp_path, capsys):
    link_dir = tmp_path / "new" / "links"
    truth = tmp_path / "truth.csv"
    assert main(["emulate", "--duration", "0.3", "--link-dir", str(link_dir), "--truth", str(truth)]) == 0
    assert (link_dir / "sensor").is_symlink() and (link_dir / "servo").is_symlink()
    text = truth.read_text()
    assert "e+" not in text and "e-" not in text
    first = text.splitlines()[1].split(",")
    assert first[0] == "1" and len(first) == 6 and first[5] == "-1"


@pytest.mark.slow
def test_sigterm_stops_emulate_with_its_truth_written_as_ctrl_c_does(tmp_path):
    from hardware.emulator import spawn_emulator

    truth = tmp_path / "truth.csv"
    proc, _ = spawn_emulator(60.0, tmp_path / "links", ["--truth", str(truth)])
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)  # as `timeout` and schedulers stop it
    assert proc.wait(30) == 0
    rows = truth.read_text().splitlines()
    assert rows[0].startswith("seq,") and len(rows) > 10


def test_the_emulators_walk_is_one_sensor_session(paper_cfg):
    """The emulator's offsets are drawn once: the unloaded field in swing stays put from stride
    to stride (drift 0.5 uT/sqrt(s) and noise only), and each stride starts on the sample the
    last one ended on. Each stride was once a new session, 20 uT (SD) of offset away from the
    last, which the deployer's force models read as 50-390 N in swing."""
    from hardware.emulator import Emulator

    emulator = Emulator(paper_cfg, HardwareConfig())
    try:
        swing_means, t_s = [], 0.0
        for _ in range(6):
            ended = emulator._samples
            unloaded = ended.forces_N.sum(axis=1) == 0.0
            swing_means.append(ended.channels_uT[unloaded].mean(axis=0))
            for _ in range(int(emulator.batch.steps_in_stride[0])):
                emulator._model_step(t_s)
                t_s += 0.01
            began = emulator._samples
            assert emulator.batch.step_index[0] == 0 and began is not ended  # a new stride's samples
            assert np.array_equal(began.channels_uT[0], ended.channels_uT[-1])
            assert began.temperature_degC[0] == ended.temperature_degC[-1]
            assert np.array_equal(began.forces_N[0], ended.forces_N[-1])  # the truth is the sample's
        shift_uT = np.abs(np.array(swing_means) - swing_means[0]).max()
        assert shift_uT < 5.0, shift_uT
    finally:
        emulator.close()


def test_the_emulators_foot_rests_unloaded_until_rest_s_after_the_first_command(paper_cfg):
    """`--rest-s`: no command, no walk; the rest's frames read the session at zero force (its
    drift goes on) with a zero truth, the ankle still; the walk starts `rest_s` after the first
    command, on the rest's last sample."""
    from envs.simulator import S_THETA
    from hardware.emulator import Emulator

    emulator = Emulator(paper_cfg, HardwareConfig(), rest_s=0.05)
    try:
        ankle_deg = float(emulator.batch.state[0, S_THETA])
        rest_samples = []
        for k in range(10):  # 0.1 s without a command
            emulator._model_step(0.01 * k)
            rest_samples.append(emulator._samples.channels_uT[0].copy())
            _, truth = emulator._frame(0.01 * k, 0.5)
            assert truth[:2] == (0.0, 0.0)
        assert emulator.resting and float(emulator.batch.state[0, S_THETA]) == ankle_deg
        assert len({tuple(r) for r in rest_samples}) > 1  # a live session, not one frozen frame
        emulator.command_log.append((0.1, 0.0, 1))  # the deployer's first command (its tare's)
        t_s = 0.1
        while emulator.resting:
            last_rest_uT = emulator._samples.channels_uT[0].copy()
            emulator._model_step(t_s)
            t_s += 0.01
        assert 0.15 <= t_s <= 0.17
        first_stride = emulator._samples
        assert np.array_equal(first_stride.channels_uT[0], last_rest_uT)  # the walk starts on it
        assert (first_stride.forces_N[0] == 0.0).all() and first_stride.forces_N.max() > 300.0
        emulator._model_step(t_s)
        assert emulator.batch.step_index[0] == 1  # walking
    finally:
        emulator.close()


# ---- end to end against the emulator -------------------------------------------------------


def read_rows(path) -> list[dict]:
    """The log's cycle rows (the stop's row, which every log ends with, checked and left out)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    stop = rows.pop()
    assert stop["cycle"] == "" and stop["in_safe"] == "1"
    assert stop["events"].startswith("stop: safe setting sent")
    return rows


def check_watchdog_entries(rows: list[dict], safe_deg: float) -> int:
    """Every entry into the safe setting comes within the watchdog time, one cycle and the
    scheduling allowance of the last fresh frame; and no cycle that starts after the
    watchdog's expiry sends anything but the safe setting (load cannot break that one)."""
    t = np.array([float(r["time_s"]) for r in rows])
    commands = np.array([float(r["command_servo_deg"]) for r in rows])
    safe = np.array([int(r["in_safe"]) for r in rows])
    has_frame = np.array([bool(r["frame_seq"]) for r in rows])
    frame_times = t[has_frame]
    last_fresh = np.array(
        [frame_times[frame_times <= tk].max() if (frame_times <= tk).any() else -np.inf for tk in t]
    )
    expired = t - last_fresh > WATCHDOG_S
    assert np.allclose(commands[expired], safe_deg) and safe[expired].all()
    entries = np.flatnonzero((safe[1:] == 1) & (safe[:-1] == 0)) + 1
    for k in entries:
        assert t[k] - last_fresh[k] <= WATCHDOG_S + PERIOD_S + SCHEDULING_ALLOWANCE_S, t[k] - last_fresh[k]
        assert math.isclose(commands[k], safe_deg)
    return len(entries)


def check_commands_in_travel_and_rate(rows: list[dict], safe_deg: float) -> None:
    t = np.array([float(r["time_s"]) for r in rows])
    commands = np.array([float(r["command_servo_deg"]) for r in rows])
    assert commands.min() >= -60.0 and commands.max() <= 60.0
    steps = np.abs(np.diff(commands))
    allowed = 400.0 * np.minimum(np.diff(t) + 2e-6, PERIOD_S) + 2e-4  # the log's rounding
    to_safe = np.isclose(commands[1:], safe_deg)
    assert (steps[~to_safe] <= allowed[~to_safe]).all()


@pytest.fixture(scope="module")
def emulated_run(quick_cfg, tmp_path_factory):
    """Deploy for 6 s against the emulator with a stall at 1.5 s, an unplug at 3.5 s and
    garbage bursts; returns the log rows, the emulator's truth, the summary and the deployer."""
    work = tmp_path_factory.mktemp("emulated")
    truth = work / "truth.csv"
    faults = ["--stall", "1.5:0.3", "--unplug", "3.5:0.6", "--garbage-per-s", "3"]
    args = ["--truth", str(truth), *faults, *[a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]]
    summary, deployer, _ = deploy_on_emulator(quick_cfg, "feedforward:sensed", 6.0, work, args)
    return read_rows(work / "log.csv"), np.loadtxt(truth, delimiter=",", skiprows=1), summary, deployer


@pytest.mark.slow
def test_deploy_keeps_time_and_estimated_forces_track_the_truth(emulated_run):
    rows, truth, summary, _ = emulated_run
    # ticks more than half a period late are counted as missed: with the other jobs of this
    # 2-core machine (load average 8-17) 1-4 % are; the typical tick is on time whatever the load
    assert summary.loop["on_time_fraction"] >= 0.9 and summary.loop["tick_lateness_p50_ms"] < 1.0
    assert len(rows) == summary.loop["cycles"] and summary.loop["frame_cycles"] > 0.8 * summary.frames
    matched = force_error_by_stride(rows, truth)
    est, ref = matched["estimate_N"], matched["true_N"]
    assert len(est) > 400
    rmse = np.sqrt(np.mean((est - ref) ** 2, axis=0))
    # within 5 % of each module's peak: 1.3 % rearfoot and 3.3 % forefoot (quick models, no tare,
    # re-zeroed in swing). While each emulated stride was a new sensor session it was 3.2 / 5.2 %.
    assert (rmse < 0.05 * ref.max(axis=0)).all(), rmse


@pytest.mark.slow
def test_commands_stay_in_travel_and_rate_and_stall_and_unplug_reach_the_safe_setting(emulated_run):
    rows, _, summary, deployer = emulated_run
    safe_deg = deployer.guard.safe_servo_deg
    check_commands_in_travel_and_rate(rows, safe_deg)
    assert check_watchdog_entries(rows, safe_deg) >= 2  # the stall and the unplug
    assert sum(int(r["in_safe"]) for r in rows[-50:]) == 0  # recovered and controlling at the end
    assert summary.safety["watchdog_trips"] >= 2 and deployer.sensors.link.disconnects >= 1
    assert summary.drops["skipped_bytes"] > 0 and summary.acks > 400
    events = event_counts(rows)  # the log's events column counts what the summary counts
    assert events["rate limited"] == summary.safety["rate_limited"] > 0
    assert events["watchdog"] == summary.safety["watchdog_trips"]


@pytest.mark.slow
def test_review_turns_the_log_into_plots(emulated_run, tmp_path):
    rows, truth, summary, _ = emulated_run
    log = tmp_path / "log.csv"
    with log.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    truth_csv = tmp_path / "truth.csv"
    np.savetxt(truth_csv, truth, delimiter=",", comments="", header=",".join(TRUTH_COLUMNS))
    text = review(log, tmp_path / "review", tmp_path / "tb", truth_csv=truth_csv)
    assert "cycles over" in text and (tmp_path / "review" / "deploy_review.png").stat().st_size > 10_000
    assert f"rate limited {summary.safety['rate_limited']}" in text
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert "forces against the truth" in text
    assert (tmp_path / "review" / "force_error_by_stride.png").is_file()


@pytest.mark.slow
def test_deploy_over_tcp_sockets_with_an_unplug_never_stalls_the_loop(quick_cfg, tmp_path):
    quick = [a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]
    summary, deployer, ports = deploy_on_emulator(
        quick_cfg, "rule-based", 4.0, tmp_path, ["--transport", "socket", "--unplug", "1.5:0.6", *quick]
    )
    assert ports["sensor_port"].startswith("socket://127.0.0.1:")
    rows = read_rows(tmp_path / "log.csv")
    t = np.array([float(r["time_s"]) for r in rows])
    # closing the lost socket (300 ms in pyserial) and reconnecting happen off the loop thread:
    # no gap between cycles comes near 300 ms
    assert np.diff(t).max() < PERIOD_S * 1.5 + SCHEDULING_ALLOWANCE_S
    assert check_watchdog_entries(rows, deployer.guard.safe_servo_deg) == 1
    assert deployer.sensors.link.disconnects == 1 and deployer.sensors.link.opens == 2
    assert summary.safety["watchdog_trips"] == 1 and sum(int(r["in_safe"]) for r in rows[-50:]) == 0
    assert summary.frames > 250 and summary.acks > 250


@pytest.mark.slow
def test_deploy_on_the_anyskin_stream_with_a_stall(quick_cfg, tmp_path):
    """AnySkin frames carry no sequence number: every valid one is fresh, and a stall still
    reaches the safe setting in time."""
    quick = [a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]
    anyskin = ["--hw-set", "sensor.protocol=anyskin"]
    summary, deployer, _ = deploy_on_emulator(
        quick_cfg,
        "rule-based",
        3.0,
        tmp_path,
        ["--stall", "1.5:0.3", *anyskin, *quick],
        hw=HardwareConfig(sensor={"protocol": "anyskin"}),
    )
    rows = read_rows(tmp_path / "log.csv")
    loop = summary.loop
    assert summary.frames > 200 and loop["frame_cycles"] > 0.7 * loop["cycles"]  # frames wake the loop
    assert check_watchdog_entries(rows, deployer.guard.safe_servo_deg) == 1
    check_commands_in_travel_and_rate(rows, deployer.guard.safe_servo_deg)


@pytest.mark.slow
def test_sensor_frames_at_1_khz_drive_the_cycles(quick_cfg, tmp_path):
    """Frames, not the 100 Hz tick, wake the loop; a cycle acts on the newest frame (on a busy
    machine several may wait, and the older ones are stale)."""
    quick = [a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]
    truth = tmp_path / "truth.csv"
    summary, deployer, _ = deploy_on_emulator(
        quick_cfg,
        "feedforward:sensed",
        2.0,
        tmp_path,
        ["--frame-rate-hz", "1000", "--truth", str(truth), *quick],
    )
    loop = summary.loop
    assert summary.frames > 1500 and loop["frame_cycles"] > 0.95 * loop["cycles"] > 400
    latency_ms, _ = latencies_ms(truth)  # of every frame sent while the deployer ran
    assert len(latency_ms) >= loop["frame_cycles"] - 5
    assert np.median(latency_ms) < 2.0  # a tick-driven 100 Hz loop would give ~5 ms
    check_commands_in_travel_and_rate(read_rows(tmp_path / "log.csv"), deployer.guard.safe_servo_deg)


@pytest.mark.slow
def test_ctrl_c_stops_a_deploy_cleanly_at_the_safe_setting(quick_cfg, tmp_path):
    import subprocess
    import sys

    from hardware.emulator import spawn_emulator
    from tests.conftest import ROOT

    quick = [a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]
    truth = tmp_path / "truth.csv"
    emulator, ports = spawn_emulator(
        8.0, tmp_path, ["--clock-from-first-command", "--truth", str(truth), *quick]
    )
    deploy = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ankle.cli",
            "deploy",
            "--quiet",
            "--sensor-port",
            ports["sensor_port"],
            "--servo-port",
            ports["servo_port"],
            "--log",
            str(tmp_path / "log.csv"),
            *quick,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    log = tmp_path / "log.csv"
    wait_until(lambda: log.is_file() and log.read_text().count("\n") > 300, timeout_s=60.0)  # ~3 s of control
    deploy.send_signal(signal.SIGINT)
    out, err = deploy.communicate(timeout=30)
    emulator.wait(timeout=60)
    assert deploy.returncode == 0 and "stopped: SIGINT" in out and "Traceback" not in err, err
    rows = read_rows(tmp_path / "log.csv")  # closed and complete: every row has every column
    assert len(rows) > 100 and all(r["events"] is not None for r in rows)
    commands = np.loadtxt(truth.with_suffix(".commands.csv"), delimiter=",", skiprows=1, ndmin=2)
    assert np.allclose(commands[-3:, 1], 0.0)  # the safe setting (servo 0 deg), sent on the way out
    assert not np.allclose(commands[:-3, 1], 0.0)  # it was controlling before


@pytest.mark.slow
def test_a_trained_policy_bundle_deploys_against_the_emulator(quick_cfg, tmp_path):
    from agents.train_config import load_train_config
    from agents.training import train
    from tests.conftest import ROOT

    run = tmp_path / "run"
    tiny = [
        "total_timesteps=2048",
        "n_envs=8",
        "hyperparameters.n_steps=128",
        "hyperparameters.batch_size=256",
        "hyperparameters.n_epochs=1",
        "eval.seeds=1",
        "eval.every_steps=100000",
        "torch_threads=1",
        *(f"overrides={QUICK_FORCE_MODEL}",),
    ]
    train(run, load_train_config(ROOT / "configs" / "train" / "ppo.yaml", tiny), progress=False)
    cfg = load_config(run / "config.yaml")
    summary, _, _ = deploy_on_emulator(cfg, f"policy:{run / 'final'}", 3.0, tmp_path)
    assert summary.loop["on_time_fraction"] >= 0.9 and summary.frames > 250
    rows = [r for r in read_rows(tmp_path / "log.csv") if r["observation"]]
    assert len(rows) > 250 and len(rows[-1]["observation"].split()) == 6
    assert summary.safety["exceptions"] == 0
    anyskin = HardwareConfig(sensor={"protocol": "anyskin"})  # no ankle encoder in that stream
    deploy = open_deployer(cfg, anyskin, f"policy:{run / 'final'}", "loop://", "loop://", tmp_path / "l.csv")
    with pytest.raises(ConfigError, match="observes the ankle angle"), deploy:
        pass



def _emulation_must_not_start(*args, **kwargs):
    raise AssertionError("the emulation started before its output paths were checked")


@pytest.mark.parametrize(
    "option, name, words",
    [
        ("--truth", ".", "is a directory; give a file path"),
        ("--truth", "missing/truth.csv", "{tmp}/missing is not an existing folder"),
        ("--link-dir", "links.txt", "is a file; give a folder path"),
        ("--link-dir", "links.txt/sub", "{tmp}/links.txt is not an existing folder"),
    ],
)
def test_emulate_checks_its_output_paths_before_it_runs(capsys, tmp_path, monkeypatch, option, name, words):
    (tmp_path / "links.txt").write_text("")
    monkeypatch.setattr("hardware.emulator.Emulator", _emulation_must_not_start)
    path = tmp_path / name
    err = _one_line_error(capsys, ["emulate", "--duration", "1", option, str(path)])
    assert err == f"ankle: config error: {option} {path}: {words.format(tmp=tmp_path)}"


def test_emulate_refuses_a_truth_in_a_folder_it_cannot_write(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr("hardware.emulator.Emulator", _emulation_must_not_start)
    # as root every folder is writable: the check's answer is faked instead
    monkeypatch.setattr("ankle.hardware_commands.os.access", lambda path, mode: Path(path) != tmp_path)
    truth = tmp_path / "t.csv"
    err = _one_line_error(capsys, ["emulate", "--duration", "1", "--truth", str(truth)])
    assert err == f"ankle: config error: --truth {truth}: folder {tmp_path} is not writable"


@pytest.mark.parametrize("seed", ["-1", "x"])
def test_emulate_names_the_option_of_a_bad_seed(capsys, seed):
    with pytest.raises(SystemExit) as exit_:
        main(["emulate", "--seed", seed])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith("ankle emulate: error: argument --seed: ")
    assert "Traceback" not in err


def _five_cycles() -> list[list[str]]:
    """A deploy log's header and five cycles (uneven periods, as a real loop's)."""
    from hardware.cycle_log import LOG_COLUMNS

    cells = {"stance": "swing", "events": ""}
    times = (0.0, 0.011, 0.019, 0.031, 0.04)
    cycles = [[cells.get(c, f"{t:.4f}" if c == "time_s" else "1") for c in LOG_COLUMNS] for t in times]
    return [list(LOG_COLUMNS), *cycles]


def _review_of(capsys, tmp_path: Path, rows: list[list[str]]) -> tuple[Path, str]:
    log = tmp_path / "log.csv"
    with log.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return log, _one_line_error(capsys, ["review", str(log), "--out", str(tmp_path / "r")])


def test_review_refuses_a_truncated_row_or_a_bad_number_with_file_and_line(capsys, tmp_path):
    rows = _five_cycles()
    header = rows[0]
    with (tmp_path / "good.csv").open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    assert main(["review", str(tmp_path / "good.csv"), "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    cut = [*rows[:3], rows[3][:5], *rows[4:]]
    log, err = _review_of(capsys, tmp_path, cut)
    assert err.startswith(f"ankle: error: {log}:4: 5 cells, the header has {len(header)}: no {header[5]}, ")
    garbled = [row.copy() for row in rows]
    garbled[2][header.index("command_servo_deg")] = "x"
    log, err = _review_of(capsys, tmp_path, garbled)
    assert err == f"ankle: error: {log}:3: 'x' in column command_servo_deg is not a number"


def test_the_deploy_summary_reads_as_words_not_python_dicts():
    from hardware.deploy import DeploySummary

    loop = dict.fromkeys(("cycles", "frame_cycles", "tick_cycles", "misses"), 0) | dict.fromkeys(
        ("work_p50_ms", "work_p99_ms", "response_p50_ms", "response_p99_ms"), 0.5)
    summary = DeploySummary(loop, 100, {"crc": 0, "bad_payloads": 2}, 3,
                            {"clamped": 0, "rate_limited": 12, "watchdog_trips": 1}, 90, "duration",
                            "servo commands written 95, write failures 5").text()
    assert "{" not in summary and "'" not in summary
    assert "drops during the run: bad payloads 2;" in summary
    assert "safety: rate limited 12, watchdog trips 1; servo acks 90" in summary
    assert summary.endswith("servo commands written 95, write failures 5")
    quiet = DeploySummary(loop, 100, {"crc": 0}, 0, {"clamped": 0}, 90, "duration", "").text()
    assert "drops during the run: none;" in quiet and "safety: none;" in quiet
