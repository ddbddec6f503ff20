"""Hardware side: safety layer, fixed-rate loop, serial link, and deployment end to end
against the emulator (stall, unplug and garbage injected)."""

from __future__ import annotations

import csv
import math
import os
import signal
import threading
import time

import numpy as np
import pytest

from agents.config import load_config
from hardware.bench import deploy_on_emulator
from hardware.cli import build_deployer
from hardware.config import HardwareConfig, LinkConfig, SafetyConfig
from hardware.link import SerialLink
from hardware.loop import FixedRateLoop
from hardware.safety import SafetyGuard
from tests.conftest import PAPER_YAML, ROOT

QUICK_FORCE_MODEL = ["sensing.force_model.epochs=50"]  # ~10 s to train once, then cached


def guard() -> SafetyGuard:
    return SafetyGuard(SafetyConfig(), -60.0, 60.0, safe_servo_deg=0.0, loop_period_s=0.01)


def test_safety_guards_nan_clamps_rate_limits_and_trips_the_watchdog():
    g = guard()
    for k in range(6):  # a healthy stream first
        g.frame_arrived(0.01 * k)
        g.command(0.0, 0.01 * k)
    assert not g.in_safe
    assert g.command(40.0, 0.06) == pytest.approx(4.0)  # 400 deg/s x 10 ms
    g.frame_arrived(0.07)
    assert g.command(500.0, 0.07) == pytest.approx(8.0) and g.counters.clamped == 1
    g.frame_arrived(0.08)
    assert g.command(float("nan"), 0.08) == 0.0 and g.counters.nan_commands == 1
    g.frame_arrived(0.09)
    g.command(10.0, 0.09)
    assert g.command(10.0, 0.09 + 0.049) != 0.0  # within the watchdog time: still controlling
    assert g.command(10.0, 0.09 + 0.051) == 0.0 and g.in_safe and g.counters.watchdog_trips == 1
    for k in range(4):
        g.frame_arrived(0.2 + 0.01 * k)
        assert g.command(10.0, 0.2 + 0.01 * k) == 0.0  # holds until 5 healthy frames
    g.frame_arrived(0.25)
    assert g.command(10.0, 0.25) == pytest.approx(4.0) and not g.in_safe


def test_fixed_rate_loop_stops_cleanly_on_sigterm_and_restores_handlers():
    loop = FixedRateLoop(200.0)
    before = signal.getsignal(signal.SIGTERM)
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()
    stats = loop.run(lambda k, t: None)
    assert loop.stop_reason == "SIGTERM" and 40 <= stats.cycles <= 70
    assert signal.getsignal(signal.SIGTERM) is before
    assert stats.summary()["on_time_fraction"] > 0.95


def test_link_over_loop_url_and_a_missing_device_never_raise():
    link = SerialLink("loop://", 115200, LinkConfig())
    assert link.write(b"abc") and link.read_available() == b"abc"
    missing = SerialLink("/dev/does-not-exist", 115200, LinkConfig(reconnect_interval_s=0.01))
    assert not missing.connected and missing.read_available() == b"" and not missing.write(b"x")


@pytest.fixture(scope="module")
def emulated_run(tmp_path_factory):
    """Deploy for 6 s against the emulator with a stall at 1.5 s, an unplug at 3.5 s and
    garbage bursts; returns the log rows, the emulator's truth and the deploy summary."""
    os.chdir(ROOT)
    work = tmp_path_factory.mktemp("emulated")
    cfg = load_config(PAPER_YAML, QUICK_FORCE_MODEL)
    from envs.force_sensing import default_force_models

    default_force_models(cfg.dynamics(), cfg.sensing.foot, cfg.sensing.force_model)  # before the clock runs
    truth = work / "truth.csv"
    faults = ["--stall", "1.5:0.3", "--unplug", "3.5:0.6", "--garbage-per-s", "3"]
    args = ["--truth", str(truth), *faults, *[a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]]
    summary, deployer, _ = deploy_on_emulator(cfg, "feedforward:sensed", 6.0, work, args)
    with (work / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    return rows, np.loadtxt(truth, delimiter=",", skiprows=1), summary, deployer


def test_deploy_keeps_time_and_estimated_forces_track_the_truth(emulated_run):
    rows, truth, summary, _ = emulated_run
    assert summary.loop["on_time_fraction"] >= 0.99
    assert len(rows) == summary.loop["cycles"]
    true_by_seq = {int(r[0]): r[2:4] for r in truth}
    est, ref = [], []
    for r in rows:
        if r["frame_seq"] and int(r["frame_seq"]) in true_by_seq:
            est.append([float(r["force_rear_N"]), float(r["force_fore_N"])])
            ref.append(true_by_seq[int(r["frame_seq"])])
    est, ref = np.array(est), np.array(ref)
    assert len(est) > 400
    rmse = np.sqrt(np.mean((est - ref) ** 2, axis=0))
    assert (rmse < 0.06 * ref.max(axis=0)).all(), rmse  # within 6 % of each module's peak


def test_commands_stay_in_travel_and_rate_and_stall_and_unplug_reach_the_safe_setting(emulated_run):
    rows, _, summary, deployer = emulated_run
    commands = np.array([float(r["command_deg"]) for r in rows])
    safe = np.array([int(r["in_safe"]) for r in rows])
    assert commands.min() >= -60.0 and commands.max() <= 60.0
    steps = np.abs(np.diff(commands))
    to_safe = np.isclose(commands[1:], deployer.guard.safe_servo_deg)
    assert (steps[~to_safe] <= 400.0 * 0.01 + 1e-9).all()
    t = np.array([float(r["time_s"]) for r in rows])
    frame_times = t[[bool(r["frame_seq"]) for r in rows]]
    # every entry into the safe setting comes within the watchdog time (+ one cycle) of the last frame
    entries = np.flatnonzero((safe[1:] == 1) & (safe[:-1] == 0)) + 1
    assert len(entries) >= 2  # the stall and the unplug
    for k in entries:
        last_frame = frame_times[frame_times < t[k]].max()
        assert t[k] - last_frame <= 0.05 + 0.011
        assert math.isclose(commands[k], deployer.guard.safe_servo_deg)
    assert safe[-50:].sum() == 0  # recovered and controlling at the end
    assert summary.safety["watchdog_trips"] >= 2 and deployer.sensors.link.disconnects >= 1
    assert summary.drops["skipped_bytes"] > 0 and summary.acks > 400


def test_review_turns_the_log_into_plots(emulated_run, tmp_path):
    from hardware.review import review

    rows, *_ = emulated_run
    log = tmp_path / "log.csv"
    with log.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = review(log, tmp_path / "review", tmp_path / "tb")
    assert "cycles over" in text and (tmp_path / "review" / "deploy_review.png").stat().st_size > 10_000
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))


def test_exceptions_in_a_cycle_send_the_safe_setting(emulated_run):
    *_, deployer = emulated_run
    g = deployer.guard
    g.fault("RuntimeError: test")
    assert g.in_safe and g.counters.exceptions >= 1
    time.sleep(0)


def test_a_trained_policy_bundle_deploys_against_the_emulator(tmp_path):
    from agents.train_config import load_train_config
    from agents.training import train

    os.chdir(ROOT)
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
    assert summary.loop["on_time_fraction"] >= 0.99 and summary.frames > 250
    with (tmp_path / "log.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["observation"]]
    assert len(rows) > 250 and len(rows[-1]["observation"].split()) == 6
    assert summary.safety["exceptions"] == 0
    from agents.config import ConfigError

    anyskin = HardwareConfig(sensor={"protocol": "anyskin"})  # no ankle encoder in that stream
    with pytest.raises(ConfigError, match="observes the ankle angle"):
        build_deployer(
            cfg,
            anyskin,
            f"policy:{run / 'final'}",
            "loop://",
            "loop://",
            tmp_path / "l.csv",
            dry_run=True,
            live=False,
        )


def test_deploy_over_tcp_sockets_with_a_stall(tmp_path):
    os.chdir(ROOT)
    cfg = load_config(PAPER_YAML, QUICK_FORCE_MODEL)
    summary, _, ports = deploy_on_emulator(
        cfg, "rule-based", 3.0, tmp_path, ["--transport", "socket", "--stall", "1.5:0.3"]
    )
    assert ports["sensor_port"].startswith("socket://127.0.0.1:")
    assert summary.loop["on_time_fraction"] >= 0.99 and summary.frames > 250 and summary.acks > 250
    assert summary.safety["watchdog_trips"] == 1
