"""The deployer's start-up tare (`ankle deploy --tare-s`): frames at rest set the pipeline's
reference, which is reported and logged; a loaded or moving foot is refused in one line; the
log carries the re-zeroing state."""

from __future__ import annotations

import csv
import json
import threading
import time

import numpy as np
import pytest

from hardware.emulator import PseudoTerminal
from hardware.framed import PacketType, encode, sensor_payload
from hardware.hardware_config import HardwareConfig
from sensing.magnetometer import FootSensor, SensorSession
from sensing.sensing_config import FootSensingConfig
from sensing.tare import TareError
from tests.conftest import pty_deployer


class Still:
    """A controller that holds one setting (the tare must not depend on the controller)."""

    observation_names: list[str] = []
    last_observation = None

    def reset(self, n_envs: int) -> None:
        pass

    def act(self, reading):  # noqa: ANN001, ANN201
        return np.full(reading.time_s.shape, 0.0)


def _deployer(cfg, tmp_path, tare_s: float):  # noqa: ANN001, ANN202
    """A dry-run deployer with a tare of `tare_s` over two ptys (closed on leaving)."""
    hw = HardwareConfig()
    return pty_deployer(
        cfg, hw, Still(), tmp_path / "log.csv", pipeline_args=(cfg.sensing.tare, hw.loop_rate_hz),
        dry_run=True, tare_s=tare_s,
    )


def _stream(sensor: PseudoTerminal, channels: np.ndarray, stop: threading.Event) -> None:
    for seq, row in enumerate(channels, start=1):
        if stop.is_set():
            return
        values = np.hstack([np.full((10, 1), 25.0), row.reshape(10, 3)])
        sensor.write(encode(PacketType.SENSOR, seq, sensor_payload(values, 0.0, 10 * seq)))  # 100 Hz
        time.sleep(0.01)


def _run_tare(cfg, tmp_path, forces_N: np.ndarray, tare_s: float = 0.4):  # noqa: ANN001, ANN202
    session = SensorSession(FootSensor(FootSensingConfig()), 100.0, np.random.default_rng(4))
    channels = session.read(forces_N)
    with _deployer(cfg, tmp_path, tare_s) as (d, sensor, _, _):
        stop = threading.Event()
        feeder = threading.Thread(target=_stream, args=(sensor, channels, stop))
        feeder.start()
        try:
            d.tare()
            return d, channels
        finally:
            stop.set()
            feeder.join()


@pytest.mark.slow
def test_a_tare_at_rest_sets_and_logs_the_reference(quick_cfg, tmp_path, capsys):
    d, channels = _run_tare(quick_cfg, tmp_path, np.zeros((200, 2)))
    ref = d.pipeline.reference.reference_uT
    assert np.max(np.abs(ref - channels[:40].mean(axis=0))) < 10.0  # the rest's mean, to noise
    assert "tare: " in capsys.readouterr().out
    record = json.loads((tmp_path / "log.csv.tare.json").read_text())
    assert np.allclose(list(record["reference_uT"].values()), ref)
    assert any(e.startswith("tare: ") for e in d.guard.counters.events)
    forces = d.pipeline.forces(channels[:40])
    assert np.all(np.abs(forces) < 20.0)  # a tared rest reads unloaded
    with (tmp_path / "log.csv").open() as f:
        header = next(csv.reader(f))
    assert "rezero" in header and "reference_shift_uT" in header


@pytest.mark.slow
def test_a_loaded_foot_is_refused(quick_cfg, tmp_path):
    with pytest.raises(TareError, match="not unloaded"):
        _run_tare(quick_cfg, tmp_path, np.full((200, 2), 400.0))


@pytest.mark.slow
def test_a_moving_foot_is_refused(quick_cfg, tmp_path):
    moving = np.column_stack([np.linspace(0, 300, 200), np.zeros(200)])
    with pytest.raises(TareError, match="not (at rest|unloaded)"):
        _run_tare(quick_cfg, tmp_path, moving)


def test_no_frames_in_the_tare_names_the_port(quick_cfg, tmp_path):
    with _deployer(quick_cfg, tmp_path, 0.1) as (d, _, _, _), pytest.raises(TareError, match="--sensor-port"):
        d.tare()


@pytest.mark.slow
def test_a_tared_deploy_against_the_emulators_rest_then_walk(quick_cfg, tmp_path):
    """End to end: the emulator's foot rests unloaded (`--rest-s`) while the deployer tares on
    it, then walks; the tare is taken and saved, and the forces track the truth."""
    from ankle.bench_deploy import deploy_on_emulator
    from hardware.review import force_error_by_stride
    from tests.conftest import QUICK_FORCE_MODEL
    from tests.test_hardware import read_rows

    truth_csv = tmp_path / "truth.csv"
    quick = [a for kv in QUICK_FORCE_MODEL for a in ("--set", kv)]
    args = ["--rest-s", "1.5", "--truth", str(truth_csv), *quick]
    summary, _, _ = deploy_on_emulator(quick_cfg, "feedforward:sensed", 3.0, tmp_path, args, tare_s=1.0)
    record = json.loads((tmp_path / "log.csv.tare.json").read_text())
    assert record["frames"] >= 50 and record["max_sd_uT"] < quick_cfg.sensing.tare.max_rest_sd_uT
    assert summary.safety["exceptions"] == 0
    truth = np.loadtxt(truth_csv, delimiter=",", skiprows=1)
    first_command_s = np.loadtxt(truth_csv.with_suffix(".commands.csv"), delimiter=",", skiprows=1)[0, 0]
    resting = truth[:, 1] < first_command_s + 1.4
    assert resting.sum() > 100 and (truth[resting, 2:4] == 0.0).all()  # unloaded through the tare
    assert truth[~resting, 2:4].max() > 300.0  # then it walked
    matched = force_error_by_stride(read_rows(tmp_path / "log.csv"), truth)
    est, ref = matched["estimate_N"], matched["true_N"]
    rmse = np.sqrt(np.mean((est - ref) ** 2, axis=0))
    assert (rmse < 0.05 * ref.max(axis=0)).all(), rmse
