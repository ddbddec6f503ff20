"""The prototype's commands (deploy, emulate, review): argument parsing and checks only; the
work lives in hardware/deploy.py, emulator.py and review.py."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from agents.project_config import DEFAULT_PROJECT_YAML, ProjectConfig, load_config
from ankle.arguments import DEFAULTS, add_config_args, non_negative_int
from configs.schema import ConfigError
from hardware.hardware_config import DEFAULT_HARDWARE_YAML, HardwareConfig, load_hardware


def _check(option: str, value: float | None, low: float, high: float = math.inf, above: bool = False) -> None:
    """A numeric option finite and within [low, high] (`above`: strictly above low); None
    (not given) passes. One line naming the option, the value and what is allowed if not."""
    if value is None:
        return
    if not (math.isfinite(value) and (value > low if above else value >= low) and value <= high):
        bound = f"> {low:g}" if above else f">= {low:g}"
        allowed = f"{bound} and <= {high:g}" if math.isfinite(high) else bound
        raise ConfigError(f"{option} {value:g}: must be a finite number {allowed}")


def _check_output(option: str, path: Path | None, folder: bool = False) -> None:
    """An output path, checked before anything runs (emulate writes its truth only at the end:
    a bad path would lose the whole run). A file must not be a directory and is written into
    its folder as it is; a folder must not be a file and is created with its parents. None
    (not given) passes."""
    if path is None:
        return
    kind = "folder" if folder else "file"
    if path.exists() and path.is_dir() != folder:
        raise ConfigError(f"{option} {path}: is a {'file' if folder else 'directory'}; give a {kind} path")
    base = next(p for p in (path, *path.parents) if p.exists()) if folder else path.parent
    if not base.is_dir():
        raise ConfigError(f"{option} {path}: {base} is not an existing folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {path}: folder {base} is not writable")


def parse_windows(option: str, text: str | None) -> list[tuple[float, float]]:
    """'2.0:0.3,5:1' -> [(2.0, 0.3), (5.0, 1.0)] (start s : length s)."""
    if not text:
        return []
    try:
        windows = [tuple(float(v) for v in part.split(":")) for part in text.split(",")]
    except ValueError:
        windows = []
    if not windows or any(
        len(w) != 2 or w[0] < 0 or w[1] <= 0 or not all(map(math.isfinite, w)) for w in windows
    ):
        raise ConfigError(
            f"{option} {text!r}: expected START:LENGTH[,START:LENGTH] in s, START >= 0, LENGTH > 0"
        )
    return windows  # type: ignore[return-value]


def deploy_config_path(given: Path | None, controller: str) -> Path:
    """The project configuration of a deploy: the one given, else a policy bundle's own (the
    observation, action and sensing it was trained with), else the paper's."""
    if given is not None:
        return given
    if controller.startswith("policy:"):
        from agents.bundle import bundle_dir_of

        bundle_yaml = bundle_dir_of(controller.removeprefix("policy:")) / "config.yaml"
        if bundle_yaml.is_file():
            return bundle_yaml
    return Path(DEFAULT_PROJECT_YAML)


def cmd_deploy(args: argparse.Namespace) -> int:
    from hardware.deploy import open_deployer
    from hardware.web_view import web_view

    _check("--duration", args.duration, 0.0, above=True)
    _check("--tare-s", args.tare_s, 0.0)
    config = deploy_config_path(args.config, args.controller)
    cfg = load_config(config, args.overrides)
    hw = load_hardware(args.hardware_config, args.hw_overrides)
    print(f"configuration: {config}", flush=True)
    with (
        web_view(hw.view, args.view, args.view_port) as view,
        open_deployer(
            cfg,
            hw,
            args.controller,
            args.sensor_port,
            args.servo_port,
            args.log,
            args.dry_run,
            live=not args.quiet,
            models=args.force_models,
            view=view,
            tare_s=args.tare_s,
        ) as deployer,
    ):
        print(deployer.force_models_note, flush=True)
        print(
            f"deploying {args.controller} at {hw.loop_rate_hz:g} Hz (a cycle per fresh frame, at least "
            f"one per tick): sensors {args.sensor_port} ({hw.sensor.protocol}), servo {args.servo_port}"
            f"{' (dry run)' if args.dry_run else ''}; log {args.log}; Ctrl-C stops",
            flush=True,
        )
        summary = deployer.run(args.duration)
    print(summary.text())
    print(f"wrote {args.log}; review with: ankle review {args.log} --out DIR")
    return 0


def _emulate_simavr(args: argparse.Namespace, cfg: ProjectConfig, hw: HardwareConfig) -> int:
    """`ankle emulate --board simavr`: both firmwares in simavr, the walk as their plant."""
    from hardware.simavr_plant import SimavrPlant, parse_board_fault

    python_only = {
        "--stall": args.stall, "--unplug": args.unplug, "--garbage-per-s": args.garbage_per_s,
        "--drop-fraction": args.drop_fraction, "--frame-rate-hz": args.frame_rate_hz,
        "--link-dir": args.link_dir, "--view web": args.view == "web", "--frame-age-s": args.frame_age_s,
    }
    given = [name for name, value in python_only.items() if value]
    given += ["--transport"] if args.transport != "pty" else []
    if given:
        raise ConfigError(f"{', '.join(given)}: not with --board simavr (its faults: --board-fault)")
    faults = [parse_board_fault(spec) for spec in args.board_fault]
    from hardware.loop import realtime

    plant = SimavrPlant(cfg, hw, args.firmware_dir, seed=args.seed, rest_s=args.rest_s, faults=faults)
    with realtime(hw.realtime_priority) as note:  # the harness inherits the policy
        if note:
            print(note, file=sys.stderr, flush=True)
        ports = plant.start()
        print(json.dumps({**ports, "protocol": "framed", "board": "simavr"}), flush=True)
        try:
            plant.run(args.duration, from_first_command=args.clock_from_first_command)
        except KeyboardInterrupt:
            pass
        finally:
            plant.close()
    if args.truth:
        plant.write_truth(args.truth)
    r = plant.record
    print(
        f"simavr boards stopped after {len(r.frames)} frames, {len(r.commands)} commands, "
        f"{len(r.pulses)} servo pulses; {plant.harness_note}",
        file=sys.stderr,
    )
    return 0 if plant.returncode == 0 else 1


def _check_emulate_args(args: argparse.Namespace) -> None:
    """Every number of `ankle emulate` in its range and its outputs writable, before it starts."""
    _check("--duration", args.duration, 0.0, above=True)
    _check("--drop-fraction", args.drop_fraction, 0.0, 1.0)
    _check("--garbage-per-s", args.garbage_per_s, 0.0)
    _check("--frame-rate-hz", args.frame_rate_hz, 0.0, 5000.0, above=True)
    _check("--rest-s", args.rest_s, 0.0)
    _check("--frame-age-s", args.frame_age_s, 0.0, 1.0)
    _check_output("--truth", args.truth)
    _check_output("--link-dir", args.link_dir, folder=True)


def cmd_emulate(args: argparse.Namespace) -> int:
    from agents.interrupt import sigterm_as_ctrl_c
    from agents.scenario_runs import load_scenario
    from hardware.emulator import Emulator, Faults
    from hardware.loop import realtime
    from hardware.web_view import web_view

    cfg = load_config(args.config, args.overrides)
    if args.make_force_models:
        from hardware.force_models import make_simulated_force_models

        print(f"simulated-foot force models in {make_simulated_force_models(cfg)}")
        return 0
    _check_emulate_args(args)
    hw = load_hardware(args.hardware_config, args.hw_overrides)
    faults = Faults(
        parse_windows("--stall", args.stall),
        args.garbage_per_s,
        args.drop_fraction,
        parse_windows("--unplug", args.unplug),
        from_first_command=args.clock_from_first_command,
    )
    if args.board == "simavr":
        return _emulate_simavr(args, cfg, hw)
    if args.board_fault:
        raise ConfigError("--board-fault: needs --board simavr (the Python boards: --stall, --unplug, ...)")
    link_dir = str(args.link_dir) if args.link_dir else tempfile.mkdtemp(prefix="ankle-emulator-")
    with web_view(hw.view, args.view, args.view_port) as view:
        emulator = Emulator(
            cfg,
            hw,
            faults,
            seed=args.seed,
            link_dir=link_dir,
            transport=args.transport,
            frame_rate_hz=args.frame_rate_hz,
            view=view,
            rest_s=args.rest_s,
            scenario=load_scenario(args.scenario) if args.scenario else None,
            frame_age_s=args.frame_age_s,
        )

        def ready() -> None:
            ports = {"sensor_port": emulator.sensor_link, "servo_port": emulator.servo_link}
            print(json.dumps({**ports, "protocol": hw.sensor.protocol}), flush=True)

        try:
            with sigterm_as_ctrl_c(), realtime(hw.realtime_priority) as note:
                if note:
                    print(note, file=sys.stderr, flush=True)
                emulator.run(args.duration, on_ready=ready)
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the truth so far is written all the same
            pass
        finally:
            emulator.close()
    if args.truth:
        emulator.write_truth(args.truth)
    print(
        f"emulator stopped after {len(emulator.truth)} frames, {len(emulator.command_log)} commands",
        file=sys.stderr,
    )
    return 0


def cmd_review(args: argparse.Namespace) -> int:
    from hardware.review import review

    hw = load_hardware(args.hardware_config, [])
    print(review(args.log, args.out, args.tensorboard, loop_rate_hz=hw.loop_rate_hz, truth_csv=args.truth))
    return 0


def _hardware_args(
    p: argparse.ArgumentParser,
    config_default: str | None = DEFAULT_PROJECT_YAML,
    config_help: str = "YAML file (default: %(default)s)",
) -> None:
    """The project configuration's arguments (as every command has) plus the hardware's."""
    add_config_args(p, config_default, config_help)
    p.add_argument("--hardware-config", default=DEFAULT_HARDWARE_YAML, help="hardware YAML")
    p.add_argument(
        "--hw-set",
        dest="hw_overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a hardware value, e.g. --hw-set sensor.protocol=anyskin (repeatable)",
    )
    p.add_argument(
        "--view",
        choices=["terminal", "web"],
        default="terminal",
        help="web: also serve a live page on 127.0.0.1 (view.port in the hardware YAML)",
    )
    p.add_argument("--view-port", type=int, default=None, help="port of the web view (0: any free one)")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """The prototype's commands: deploy, emulate, review."""
    _add_deploy(sub)
    _add_emulate(sub)
    _add_review(sub)


def _add_deploy(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "deploy", help="run a controller on the prototype (or the emulator)", formatter_class=DEFAULTS
    )
    _hardware_args(
        p,
        config_default=None,
        config_help=f"YAML file (None: a policy bundle's own config.yaml, else {DEFAULT_PROJECT_YAML})",
    )
    p.add_argument(
        "--controller",
        default="feedforward:sensed",
        help="policy:BUNDLE | feedforward:sensed | rule-based | mode-aware | fixed:VALVE_DEG (oracle and the "
        "clock feedforward need the simulator)",
    )
    p.add_argument("--sensor-port", required=True, help="pyserial URL or device of the sensing board")
    p.add_argument("--servo-port", required=True, help="pyserial URL or device of the servo board")
    p.add_argument("--duration", type=float, default=None, help="seconds (None: until Ctrl-C)")
    p.add_argument(
        "--log",
        type=Path,
        default=Path("runs/deploy/log.csv"),
        help="cycle log CSV (angles *_servo_deg in servo degrees -60..60; command_valve_deg 0..270)",
    )
    p.add_argument("--dry-run", action="store_true", help="read sensors, compute, send nothing")
    p.add_argument(
        "--force-models",
        type=Path,
        default=None,
        help="dir with rear/ and fore/ force models (ankle sensing train)",
    )
    p.add_argument("--quiet", action="store_true", help="no live terminal line")
    p.add_argument(
        "--tare-s",
        type=float,
        default=0.0,
        help="seconds of rest at start-up for the tare (foot unloaded and still; 2 on a real "
        "foot); 0: none, the models read the raw field until re-zeroing in swing takes over",
    )
    p.set_defaults(func=cmd_deploy)


def _add_emulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("emulate", help="emulate the prototype on pseudo-terminals", formatter_class=DEFAULTS)
    _hardware_args(p)
    p.add_argument("--duration", type=float, default=3600.0, help="seconds")
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the subject, the gait and the sensor noise"
    )
    p.add_argument(
        "--link-dir",
        type=Path,
        default=None,
        help="folder for stable link names (created; default: a temp dir)",
    )
    p.add_argument(
        "--transport",
        choices=["pty", "socket"],
        default="pty",
        help="pseudo-terminals or TCP sockets (socket://127.0.0.1:PORT)",
    )
    p.add_argument(
        "--frame-rate-hz",
        type=float,
        default=None,
        help="sensor frames per second (default: the control rate)",
    )
    _emulate_fault_args(p)
    p.add_argument(
        "--rest-s",
        type=float,
        default=0.0,
        help="the foot rests unloaded until this long after the first servo command, then walks "
        "(for `ankle deploy --tare-s`, whose tare holds the safe setting); 0: it walks from the start",
    )
    p.add_argument(
        "--truth", type=Path, default=None, help="write true forces (CSV) and commands (.commands.csv)"
    )
    p.add_argument(
        "--scenario",
        default=None,
        help="walk this scenario set's subject for --seed (e.g. walk-example, walks-held-out: a "
        "walk of ramps, stairs, standing and speed changes); default: the configuration's steady gait",
    )
    p.add_argument(
        "--make-force-models",
        action="store_true",
        help="train the simulated foot's force models that `ankle deploy` uses on this stream, then exit",
    )
    p.add_argument(
        "--frame-age-s",
        type=float,
        default=0.0,
        help="frames carry the walk this long before they leave (a real board's conversion and "
        "read-out: the simavr streamer's 8.7 ms); 0: as it is",
    )
    _emulate_board_args(p)
    p.set_defaults(func=cmd_emulate)


def _emulate_fault_args(p: argparse.ArgumentParser) -> None:
    """The Python boards' faults: stalls, unplugs, garbage, dropped frames, and their clock."""
    p.add_argument("--stall", default=None, help="stall windows START:LENGTH[,...] in s")
    p.add_argument("--unplug", default=None, help="unplug windows START:LENGTH[,...] in s")
    p.add_argument("--garbage-per-s", type=float, default=0.0, help="garbage bursts per second")
    p.add_argument("--drop-fraction", type=float, default=0.0, help="share of frames dropped (0..1)")
    p.add_argument(
        "--clock-from-first-command",
        action="store_true",
        help="count the fault windows and --duration from the first servo command (tests: the "
        "deployer's start-up does not shift them)",
    )


def _emulate_board_args(p: argparse.ArgumentParser) -> None:
    """Which boards: the Python ones, or both firmwares in simavr (their faults, their build)."""
    p.add_argument(
        "--board",
        choices=["python", "simavr"],
        default="python",
        help="the boards: emulated in Python, or both firmwares in simavr with ten simulated "
        "MLX90393 (docs/hardware-in-the-loop.md; `make firmware` first)",
    )
    p.add_argument(
        "--firmware-dir",
        type=Path,
        default=Path("build/firmware"),
        help="--board simavr: where `make firmware` put them",
    )
    p.add_argument(
        "--board-fault",
        action="append",
        default=[],
        help="--board simavr: chipK-nack|stuck|error, bus-hang, sensor-noise=P, servo-noise=P @START+LENGTH, "
        "or sensor-reset@START (s, on the run's clock); repeatable",
    )


def _add_review(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "review", help="plots and TensorBoard scalars from a deploy log", formatter_class=DEFAULTS
    )
    p.add_argument("log", type=Path, help="the cycle log CSV an `ankle deploy` wrote (--log)")
    p.add_argument(
        "--out", type=Path, default=Path("runs/review"), help="folder for deploy_review.png, loop_timing.png"
    )
    p.add_argument(
        "--tensorboard", type=Path, default=None, help="also write TensorBoard scalars to this folder"
    )
    p.add_argument(
        "--hardware-config", default=DEFAULT_HARDWARE_YAML, help="hardware YAML of the deploy (its tick)"
    )
    p.add_argument(
        "--truth",
        type=Path,
        default=None,
        help="the emulator's truth CSV (`ankle emulate --truth`): force RMSE against it, stride by "
        "stride (first and last 20 strides), and force_error_by_stride.png",
    )
    p.set_defaults(func=cmd_review)
