"""The simavr plant's pieces that need no simulator: the board faults' grammar, the pulse map,
and the chain's latency and RMSE arithmetic on hand-made events (tests/test_simavr.py runs
the real thing)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from ankle.hil_report import (
    arm_arguments,
    arm_config,
    chain_latency_s,
    deploy_command,
    emulate_command,
    stride_rmse_10_55,
)
from configs.schema import ConfigError
from hardware.simavr_plant import parse_board_fault
from hardware.walk_model import STEP_COLUMNS


def test_board_faults_parse_into_the_harness_lines_and_bad_ones_name_the_spec():
    f = parse_board_fault("chip3-nack@1.5+0.25")
    assert (f.start_s, f.length_s, f.on, f.off) == (1.5, 0.25, "fault chip 3 nack", "fault chip 3 none")
    assert parse_board_fault("bus-hang@2+1").on == "fault bus hang"
    assert parse_board_fault("sensor-noise=0.01@0+2").on == "noise sensor 0.01"
    reset = parse_board_fault("sensor-reset@4")
    assert (reset.on, reset.off) == ("reset sensor", None)
    for bad in ("chip10-nack@1+1", "chip3-melt@1+1", "bus-hang", "bus-hang@-1+1", "servo-noise=2@1+1", "x@1"):
        with pytest.raises(ConfigError, match="--board-fault"):
            parse_board_fault(bad)


def test_chain_latency_splits_each_pulse_into_its_hops():
    """A frame converted at 0 s, its last byte out at 8.7 ms, its command at the servo board at
    10 ms; the pulse rises at 20 ms with the command's width (30 deg: 1750 us)."""
    chain = {
        "frames": [(0.0087, 5, 0.0)],
        "commands": [(0.010, 5, 30.0)],
        "pulses": [(0.000, 1500.0), (0.020, 1750.0), (0.040, 1750.0)],
    }
    hops = chain_latency_s(chain, 120.0)
    assert hops["total"].size == 1  # the second 1750 us pulse carries no new command
    uart = 15 * 10 / 115_200
    assert hops["i2c_uart"][0] == pytest.approx(0.0087)
    assert hops["host"][0] == pytest.approx(0.0013)
    assert hops["servo_frame"][0] == pytest.approx(0.020 - 0.010 - uart)
    assert hops["total"][0] == pytest.approx(0.020 + 1750e-6)
    wrong = {**chain, "pulses": [(0.020, 1600.0)]}  # not the command's width: not counted
    assert chain_latency_s(wrong, 120.0)["total"].size == 0


def test_stride_rmse_is_over_10_to_55_percent_of_whole_strides():
    rows = []
    for stride in range(3):
        for pct in np.linspace(0, 100, 101):
            row = dict.fromkeys(STEP_COLUMNS, 0.0)
            error = 2.0 if 10 <= pct <= 55 else 50.0  # outside the window: not counted
            row.update(stride=stride, gait_pct=pct, ankle_deg=error * (stride + 1), theta_ref_deg=0.0)
            rows.append([row[c] for c in STEP_COLUMNS])
    rest = [dict.fromkeys(STEP_COLUMNS, 0.0) | {"stride": -1, "ankle_deg": 99.0}]
    steps = np.array([[r[c] for c in STEP_COLUMNS] for r in rest] + rows)
    assert stride_rmse_10_55(steps) == pytest.approx([2.0, 4.0])  # the last stride may be cut short


def test_every_arm_of_the_hil_report_runs_under_one_configuration(tmp_path):
    """The emulator, the deployer and `ankle simulate` of `make hil` get one configuration: its
    simulate arm once loaded the built-in defaults, whose feedforward schedule was not the
    deployer's paper.yaml (11.41 deg against the walks' 2.64). A file with a schedule of its own
    must reach all three."""
    from agents.project_config import load_config
    from ankle.cli import build_parser
    from ankle.hardware_commands import deploy_config_path

    config = tmp_path / "other.yaml"
    schedule = [{"gait_pct": 0.0, "damper_deg": 10.0}, {"gait_pct": 30.0, "damper_deg": 250.0}]
    config.write_text(yaml.safe_dump({"controllers": {"feedforward": {"points": schedule}}}))
    sets = ["sensing.force_model.epochs=50", "ankle.inertia_kg_m2=0.02"]
    arm = [*arm_arguments(config, sets), "--hw-set", "realtime_priority=0"]
    parser = build_parser()
    emulate = parser.parse_args(emulate_command(tmp_path, "python", 30.0, 0, arm)[3:])
    ports = {"sensor_port": "a", "servo_port": "b"}
    deploy = parser.parse_args(deploy_command(tmp_path, "python", 30.0, ports, arm)[3:])
    walked = load_config(emulate.config, emulate.overrides).model_copy(update={"seed": emulate.seed})
    deployed = load_config(deploy_config_path(deploy.config, deploy.controller), deploy.overrides)
    simulated = arm_config(config, sets, seed=0)
    assert walked == deployed == simulated
    assert [p.damper_deg for p in simulated.controllers.feedforward.points] == [10.0, 250.0]
    assert simulated.ankle.inertia_kg_m2 == 0.02


def test_the_hil_stride_rmse_of_a_walk_is_ankle_simulates_on_the_same_walk(paper_cfg):
    """The walk model stepped under feedforward:sensed on the env's own sensed forces, scored
    from its control steps as `make hil` scores the boards' walks, gives `ankle simulate`'s
    per-stride RMSE: the two metrics share the reference, the window and the strides."""
    from agents.registry import make_controller
    from agents.rollout import reading_of
    from ankle.simulate import simulate
    from envs.simulator import AnkleBatch
    from hardware.walk_model import WalkModel

    batch = AnkleBatch(paper_cfg, 1)
    batch.reset(seeds=[paper_cfg.seed])
    controller = make_controller("feedforward:sensed", paper_cfg)
    controller.reset(1)
    walk = WalkModel(paper_cfg, batch, np.random.default_rng(1))
    while batch.stride_count[0] < 3:
        reading = reading_of(batch)
        walk.step(float(controller.act(reading)[0]), np.inf, float(reading.time_s[0]))
    simulated = [m["rmse_10_55_deg"] for m in simulate(paper_cfg, "feedforward:sensed", 3).metrics]
    assert stride_rmse_10_55(np.array(walk.steps)) == pytest.approx(simulated, rel=1e-9)
    assert 1.0 < simulated[0] < 5.0  # the paper's calibrated schedule (2.47 deg), not 11.41


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--board", "simavr", "--stall", "1:1"], "--stall: not with --board simavr"),
        (["--board", "simavr", "--board-fault", "chip3-melt@1+1"], "--board-fault 'chip3-melt@1+1'"),
        (["--board-fault", "bus-hang@1+1"], "--board-fault: needs --board simavr"),
        (["--board", "simavr", "--firmware-dir", "no/such"], "--firmware-dir no/such: no ankle-simavr"),
    ],
)
def test_emulate_on_simavr_refuses_bad_options_in_one_line(args, says, capsys):
    from ankle.cli import main

    assert main(["emulate", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and "\n" not in err


def test_the_python_boards_frame_age_sends_the_walk_as_it_was(paper_cfg):
    """`ankle emulate --frame-age-s`: the Python boards' counterpart of a real board's read-out
    delay; a frame 30 ms old carries what the frame of three control steps before carried."""
    from hardware.emulator import Emulator
    from hardware.hardware_config import HardwareConfig

    fresh = Emulator(paper_cfg, HardwareConfig())
    aged = Emulator(paper_cfg, HardwareConfig(), frame_age_s=0.03)
    try:
        sent = {"fresh": [], "aged": []}
        for k in range(150):
            for name, emulator in (("fresh", fresh), ("aged", aged)):
                emulator._model_step(0.01 * k)
                sent[name].append(emulator._frame(0.01 * k, 0.0)[1])
        assert max(t[0] for t in sent["fresh"]) > 100.0  # walking, not resting
        assert sent["aged"][3:] == sent["fresh"][:-3]
        assert sent["aged"][:3] == [sent["fresh"][0]] * 3  # until one is that old: the first
    finally:
        fresh.close()
        aged.close()
