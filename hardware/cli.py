"""The `ankle` entry point: agents' command line plus the hardware subcommands (deploy,
emulate, review, `ankle bench deploy`). Living here keeps the dependency one way: hardware/
imports agents/, nothing imports hardware/.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from agents.config import ConfigError, ProjectConfig, load_config
from hardware.config import HardwareConfig

DEFAULT_HARDWARE_YAML = Path("configs/hardware.yaml")


def load_hardware(path: Path | None, overrides: list[str]) -> HardwareConfig:
    chosen = path if path is not None and Path(path).is_file() else None
    if path is not None and chosen is None and path != DEFAULT_HARDWARE_YAML:
        raise ConfigError(f"--hardware-config {path}: file not found")
    return load_config(chosen, overrides, model=HardwareConfig)


def force_model_dir(cfg: ProjectConfig, given: Path | None, bundle: Path | None = None) -> Path:
    """The force models: given, else the policy bundle's own, else the configuration's, else
    the simulated-foot models the magnetometer environment uses (right for the emulator; a
    real foot needs its own, from `ankle sensing train`)."""
    if given is not None:
        return given
    if bundle is not None and (bundle / "force_model" / "rear").is_dir():
        return bundle / "force_model"
    from envs.force_sensing import resolve_force_model_dir

    return resolve_force_model_dir(
        cfg.env.observation, cfg.dynamics(), cfg.sensing.foot, cfg.sensing.force_model
    )


def build_deployer(
    cfg: ProjectConfig,
    hw: HardwareConfig,
    controller_spec: str,
    sensor_url: str,
    servo_url: str,
    log: Path,
    dry_run: bool,
    live: bool,
    models: Path | None = None,
):  # noqa: ANN201
    from agents.registry import make_controller
    from hardware.deploy import Deployer
    from hardware.link import SerialLink
    from sensing.pipeline import SensingPipeline

    controller = make_controller(controller_spec, cfg)
    builder = getattr(controller, "builder", None)  # policies build observations
    needs_angle = builder is not None and "theta_rad" in builder.names
    if needs_angle and (hw.sensor.protocol == "anyskin" or not hw.ankle_angle_in_frames):
        raise ConfigError(
            f"controller {controller_spec}: the policy observes the ankle angle, but the sensor stream "
            f"({hw.sensor.protocol}, ankle_angle_in_frames={hw.ankle_angle_in_frames}) carries none"
        )
    bundle = Path(controller_spec.partition(":")[2]) if controller_spec.startswith("policy:") else None
    model_dir = force_model_dir(cfg, models, bundle)
    pipeline = SensingPipeline.load(
        model_dir / "rear", model_dir / "fore", cfg.sensing.stance, full_scale_uT=hw.sensor.max_field_uT
    )
    sensor = SerialLink(sensor_url, hw.sensor.baud, hw.link)
    servo = SerialLink(servo_url, hw.sensor.baud, hw.link)
    return Deployer(cfg, hw, controller, pipeline, sensor, servo, log, dry_run=dry_run, live=live)


def cmd_deploy(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.overrides)
    hw = load_hardware(args.hardware_config, args.hw_overrides)
    deployer = build_deployer(
        cfg,
        hw,
        args.controller,
        args.sensor_port,
        args.servo_port,
        args.log,
        args.dry_run,
        live=not args.quiet,
        models=args.force_models,
    )
    print(
        f"deploying {args.controller} at {hw.loop_rate_hz:g} Hz: sensors {args.sensor_port} "
        f"({hw.sensor.protocol}), servo {args.servo_port}{' (dry run)' if args.dry_run else ''}; "
        f"log {args.log}; Ctrl-C stops",
        flush=True,
    )
    summary = deployer.run(args.duration)
    print(summary.text())
    print(f"wrote {args.log}; review with: ankle review {args.log} --out DIR")
    return 0


def parse_windows(text: str | None) -> list[tuple[float, float]]:
    """'2.0:0.3,5:1' -> [(2.0, 0.3), (5.0, 1.0)] (start s : length s)."""
    if not text:
        return []
    try:
        return [tuple(float(v) for v in part.split(":")) for part in text.split(",")]  # type: ignore[misc]
    except ValueError:
        raise ConfigError(f"fault window {text!r}: expected START:LENGTH[,START:LENGTH]") from None


def cmd_emulate(args: argparse.Namespace) -> int:
    from hardware.emulator import Emulator, Faults

    cfg = load_config(args.config, args.overrides)
    hw = load_hardware(args.hardware_config, args.hw_overrides)
    faults = Faults(
        parse_windows(args.stall), args.garbage_per_s, args.drop_fraction, parse_windows(args.unplug)
    )
    link_dir = args.link_dir or tempfile.mkdtemp(prefix="ankle-emulator-")
    emulator = Emulator(cfg, hw, faults, seed=args.seed, link_dir=link_dir, transport=args.transport)

    def ready() -> None:
        print(
            json.dumps(
                {
                    "sensor_port": emulator.sensor_link,
                    "servo_port": emulator.servo_link,
                    "protocol": hw.sensor.protocol,
                }
            ),
            flush=True,
        )

    try:
        emulator.run(args.duration, on_ready=ready)
    except KeyboardInterrupt:
        pass
    finally:
        emulator.close()
    if args.truth:
        import numpy as np

        np.savetxt(
            args.truth,
            np.array(emulator.truth),
            delimiter=",",
            comments="",
            header="seq,t_sent_s,force_rear_N,force_fore_N,ankle_deg",
        )
        cmds = Path(args.truth).with_suffix(".commands.csv")
        np.savetxt(
            cmds,
            np.array(emulator.command_log).reshape(-1, 3),
            delimiter=",",
            comments="",
            header="t_received_s,servo_deg,sensor_seq",
        )
    print(
        f"emulator stopped after {len(emulator.truth)} frames, {len(emulator.command_log)} commands",
        file=sys.stderr,
    )
    return 0


def cmd_review(args: argparse.Namespace) -> int:
    from hardware.review import review

    print(review(args.log, args.out, args.tensorboard))
    return 0


def _hardware_args(p: argparse.ArgumentParser) -> None:
    """The project configuration's arguments (as every command has) plus the hardware's."""
    from agents.cli import add_config_args

    add_config_args(p)
    p.add_argument(
        "--hardware-config",
        type=Path,
        default=DEFAULT_HARDWARE_YAML,
        help="hardware YAML (default: %(default)s)",
    )
    p.add_argument(
        "--hw-set",
        dest="hw_overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a hardware value, e.g. --hw-set sensor.protocol=anyskin",
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("deploy", help="run a controller on the prototype (or the emulator)")
    _hardware_args(p)
    p.add_argument(
        "--controller",
        default="feedforward:sensed",
        help="policy:BUNDLE | feedforward:sensed | rule-based | fixed:ANGLE",
    )
    p.add_argument("--sensor-port", required=True, help="pyserial URL of the sensing board")
    p.add_argument("--servo-port", required=True, help="pyserial URL of the servo board")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    p.add_argument("--log", type=Path, default=Path("runs/deploy/log.csv"), help="cycle log CSV")
    p.add_argument("--dry-run", action="store_true", help="read sensors, compute, send nothing")
    p.add_argument("--force-models", type=Path, default=None, help="dir with rear/ and fore/ models")
    p.add_argument("--quiet", action="store_true", help="no live terminal view")
    p.set_defaults(func=cmd_deploy)

    p = sub.add_parser("emulate", help="emulate the prototype on pseudo-terminals")
    _hardware_args(p)
    p.add_argument("--duration", type=float, default=3600.0, help="seconds (default 3600)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--link-dir", default=None, help="where the stable link names go")
    p.add_argument(
        "--transport",
        choices=["pty", "socket"],
        default="pty",
        help="pseudo-terminals (default) or TCP sockets (socket://127.0.0.1:PORT)",
    )
    p.add_argument("--stall", default=None, help="stall windows START:LENGTH[,...] in s")
    p.add_argument("--unplug", default=None, help="unplug windows START:LENGTH[,...] in s")
    p.add_argument("--garbage-per-s", type=float, default=0.0, help="garbage bursts per second")
    p.add_argument("--drop-fraction", type=float, default=0.0, help="share of frames dropped")
    p.add_argument("--truth", type=Path, default=None, help="write true forces and commands CSV")
    p.set_defaults(func=cmd_emulate)

    p = sub.add_parser("review", help="plots and TensorBoard scalars from a deploy log")
    p.add_argument("log", type=Path)
    p.add_argument("--out", type=Path, default=Path("runs/review"))
    p.add_argument("--tensorboard", type=Path, default=None)
    p.set_defaults(func=cmd_review)


def bench_deploy(cfg: ProjectConfig) -> str:
    from hardware.bench import bench_deploy as run

    return run(cfg)


def main(argv: list[str] | None = None) -> int:
    from agents.cli import main as agents_main

    return agents_main(argv, register=register, benches={"deploy": bench_deploy})


if __name__ == "__main__":
    sys.exit(main())
