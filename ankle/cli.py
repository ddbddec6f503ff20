"""`ankle`: the single command-line entry point of every workflow (README's table of pages lists them).

Argument parsing and dispatch only; the work lives in the modules each command names."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from agents.project_config import ProjectConfig, load_config
from ankle import hardware_commands, sensing_commands, sweep_commands
from ankle.arguments import add_config_args, name_list, non_negative, non_negative_int, positive, positive_int
from configs.schema import ConfigError

if TYPE_CHECKING:
    from envs.gait_dataset import DatasetMeta

USAGE_ERROR = 2
INTERNAL_ERROR = 1  # an exception no check foresaw: one line, and a bug to report


def _config(args: argparse.Namespace) -> ProjectConfig:
    return load_config(args.config, args.overrides)


def cmd_simulate(args: argparse.Namespace) -> int:
    from ankle.simulate import format_summary, simulate, write_outputs

    cfg = _config(args)
    run = simulate(cfg, args.controller, args.strides)
    summary = write_outputs(cfg, args.controller, run, args.out)
    print(format_summary(summary))
    print(f"wrote {args.out}/trajectory.csv, summary.json, trajectory.png, config.yaml")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from agents.train_config import load_train_config
    from agents.training import check_new_run_dir, parse_seeds, train, train_seeds

    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    if args.resume:
        if seeds is not None:
            raise ConfigError("--seeds: not with --resume (the run directory records its seeds)")
        out = args.resume
        if (out / "seeds.yaml").is_file():
            results = train_seeds(out, resume=True, overrides=args.overrides)
        else:
            results = [train(out, resume=True, overrides=args.overrides)]
    else:
        tcfg = load_train_config(args.config, args.overrides)
        out = args.out or Path("runs/train") / f"{tcfg.algorithm}-{time.strftime('%Y%m%d-%H%M%S')}"
        check_new_run_dir(out)  # refused before anything is printed
        what = f"seed {tcfg.seed}"
        if seeds:
            listed = ",".join(map(str, seeds))
            listed = listed if len(listed) <= 40 else listed[:37] + "..."
            what = f"{len(seeds)} seeds ({listed}) one after another"
        print(
            f"training {tcfg.algorithm.upper()} for {tcfg.total_timesteps:,} steps on "
            f"{tcfg.n_envs} {tcfg.vectorization} environments, {what}; run directory {out}"
        )
        results = train_seeds(out, tcfg, seeds) if seeds else [train(out, tcfg)]
    for result in results:
        stopped = " (stopped early)" if result.stopped_early else ""
        print(
            f"{result.run_dir}: {result.steps:,} steps{stopped}; best RMSE 10-55 % "
            f"{result.best_rmse:.2f} deg against the baseline's {result.baseline_rmse:.2f}"
        )
    runs = f"{out}/seed-*/" if len(results) > 1 or (out / "seeds.yaml").is_file() else f"{out}/"
    print(
        f"wrote {runs}best and final (policy bundles), tb/ (tensorboard --logdir {out}), "
        "eval/evaluations.csv, checkpoints/latest"
    )
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from agents.scenario_runs import load_scenario
    from ankle.compare import compare, write_outputs

    cfg = _config(args)
    # a set over several gait conditions is reported per condition (NAME:CONDITION)
    scenarios = [sub for name in args.scenarios for sub in load_scenario(name).split(args.group_by)]
    if args.first_seeds is not None:  # a costly controller (the oracle) on part of a set
        if args.first_seeds < 1:
            raise ConfigError(f"--first-seeds {args.first_seeds}: must be a whole number >= 1")
        scenarios = [s.first_seeds(args.first_seeds) for s in scenarios]
    comparison = compare(cfg, args.controllers, scenarios, jobs=args.jobs, cache_dir=args.cache)
    names = [s.name for s in scenarios]
    summary = write_outputs(comparison, args.controllers, names, args.out, args.tensorboard)
    print(summary)
    print(
        f"wrote {args.out}/results.csv ({len(comparison.rows)} rows), summary.md, rmse.png, "
        f"trajectories_*.png" + (f"; TensorBoard logs in {args.tensorboard}" if args.tensorboard else "")
    )
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from ankle.calibrate import calibrate_schedule
    from ankle.simulate import format_summary, prepare_out_dir, simulate, write_outputs
    from configs.loader import dump_config

    cfg = _config(args)
    if args.per_mode:
        return _calibrate_per_mode(args, cfg)
    print(f"calibrating the feedforward schedule of {args.config} (differential evolution)")
    schedule, rmse = calibrate_schedule(cfg, max_iterations=args.iterations, seed=args.seed)
    cfg.controllers.feedforward = schedule
    prepare_out_dir(args.out)
    dump_config(cfg, args.out / "calibrated.yaml")
    summary = write_outputs(cfg, "feedforward", simulate(cfg, "feedforward", 1), args.out)
    print(format_summary(summary))
    print("controllers.feedforward.points:")
    for p in schedule.points:
        print(f"  - {{gait_pct: {p.gait_pct:.2f}, damper_deg: {p.damper_deg:.1f}}}")
    print(f"best RMSE 10-55 % = {rmse:.3f} deg; wrote {args.out}/calibrated.yaml and the run")
    return 0


def _calibrate_per_mode(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    """`ankle calibrate --per-mode`: the mode-aware baseline's schedules and centroids."""
    from agents.atomic_dir import write_file
    from ankle.calibrate import calibrate_mode_aware, mode_aware_yaml

    print(f"calibrating the mode-aware classes of {args.config} (differential evolution per class)")
    mode_aware, rmse = calibrate_mode_aware(cfg, max_iterations=args.iterations, seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    command = " ".join(["ankle", *sys.argv[1:]])
    write_file(args.out / "mode_aware.yaml", mode_aware_yaml(mode_aware, rmse, command))
    for name, value in rmse.items():
        print(f"  {name:>15}: best RMSE over its mode's window {value:.3f} deg")
    print(f"wrote {args.out}/mode_aware.yaml (the controllers.mode_aware section)")
    return 0


def cmd_gait_import(args: argparse.Namespace) -> int:
    from envs.gait_dataset import load_dataset

    modes = [m for m in ("angle", "opensim_ik", "c3d", "trials") if getattr(args, m) is not None]
    if len(modes) != 1:
        raise ConfigError("gait import: give one of --angle (CSV curves), --opensim-ik, --c3d, --trials")
    if modes[0] == "angle":
        meta = _import_csv_curves(args)
    else:
        stray = [f"--{o}" for o in ("moment", "meta", "cop") if getattr(args, o) is not None]
        if stray:
            raise ConfigError(f"gait import: {', '.join(stray)} go with --angle (CSV curves), not lab files")
        meta = _import_lab_files(args)
    dataset = load_dataset(args.out)
    n_derived = len(dataset.derived_forces)
    derived = ""
    if n_derived:
        derived = f"; plantar forces derived from the moment for {n_derived} of them (no --grf)"
    print(f"wrote {args.out}: {len(meta.conditions)} conditions ({', '.join(list(meta.conditions)[:6])}"
          f"{', ...' if len(meta.conditions) > 6 else ''}){derived}")
    print(f"use it with --set gait.dataset={args.out} --set gait.task={next(iter(meta.conditions))}")
    return 0


def _import_csv_curves(args: argparse.Namespace) -> DatasetMeta:
    from envs.gait_import import import_dataset

    if args.moment is None or args.meta is None:
        raise ConfigError("gait import --angle: --moment and --meta are required too")
    files = {"angle": args.angle, "moment": args.moment}
    files |= {q: getattr(args, q) for q in ("grf", "cop") if getattr(args, q) is not None}
    units = {"angle": args.angle_unit or "deg", "moment": args.moment_unit or "Nm_per_kg",
             "grf": args.grf_unit, "cop": args.cop_unit}
    return import_dataset(files, units, args.meta, args.out, args.name, args.source, args.licence)


def _import_lab_files(args: argparse.Namespace) -> DatasetMeta:
    from dataclasses import fields

    from envs.gait_conventions import Conventions
    from envs.lab_import import (
        TRIAL_COLUMNS,
        ReaderOptions,
        TrialSpec,
        build_trial,
        import_trials,
        trials_from_csv,
    )

    if args.trials is not None:  # one trial's options (TrialSpec's, set apart from its default) would be lost
        own = [f for f in fields(TrialSpec) if f.name not in ("ik", "id", "c3d")]
        if given := [f"--{f.name.replace('_', '-')}" for f in own if getattr(args, f.name) != f.default]:
            raise ConfigError(
                f"gait import --trials: {', '.join(given)} describe one trial; give them in the trials CSV "
                f"(columns {', '.join(TRIAL_COLUMNS)})"
            )
    conventions = Conventions(
        args.angle_unit, args.angle_positive, args.moment_unit, args.moment_positive, args.moment_frame
    )
    options = ReaderOptions(
        conventions, args.grf_threshold_n, args.c3d_angle, args.c3d_moment, args.c3d_component
    )
    if args.trials is not None:
        trials = trials_from_csv(args.trials, options)
    else:
        spec = TrialSpec(
            args.subject, args.trial, args.side, args.opensim_ik, args.opensim_id, args.grf, args.grf_column,
            args.c3d, args.c3d_events, args.model, args.body_mass_kg, args.events, args.foot_strikes,
            args.foot_offs,
        )
        trials = [build_trial(spec, options)]
    meta, results = import_trials(trials, args.strides, args.out, args.name, args.source, args.licence)
    for r in results:
        refused = f"; {r.cut.refusal_summary()}" if r.cut.refused else ""
        print(f"{r.trial.label} side {r.trial.side} ({r.trial.subject}, {r.trial.body_mass_kg:g} kg): "
              f"{len(r.strides)} stride(s) from {r.trial.events.source}{refused}; {'; '.join(r.notes)}")
    return meta


def cmd_damper_fit(args: argparse.Namespace) -> int:
    from agents.plots import damper_fit_figure, save
    from envs.damper_fit import fit_damper_csv

    fit = fit_damper_csv(args.data, args.quasi_static_m_s)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"quasi-static: k_r = {fit.spring_k_N_per_m:.1f} N/m, F0 = {fit.preload_N:.2f} N")
    for phi, b in zip(fit.angles_deg, fit.damping_Ns_per_m):
        print(f"  phi = {phi:6.1f} deg: b = {b:10.1f} N s/m")
    print(
        f"b(phi) = {fit.fit_A_Ns_per_m:.3f} exp({fit.fit_k_per_deg:.5f} phi) + "
        f"{fit.fit_c_Ns_per_m:.2f} N s/m, R^2 = {fit.r_squared:.4f}"
    )
    (args.out / "damper_fit.yaml").write_text(fit.config_snippet())
    save(damper_fit_figure(fit), args.out / "damper_fit.png")
    snippet = args.out / "damper_fit.yaml"
    print(f"wrote {snippet} (a partial configuration) and damper_fit.png")
    print(f"apply it: --config {snippet} (the rest as configs/paper.yaml), or over another --config:")
    print("  " + " ".join(f"--set {line}" for line in fit.set_lines()))
    return 0


def cmd_damper_example(args: argparse.Namespace) -> int:
    import csv

    import numpy as np

    from envs.damper_fit import COLUMNS, synthetic_bench_data

    data = synthetic_bench_data(np.random.default_rng(args.seed), noise_N=args.noise_N)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        writer.writerows(zip(*(data[c] for c in COLUMNS)))
    print(
        f"wrote {args.out}: {len(data['force_N'])} rows generated from the paper's fit "
        f"(74.41, 0.02556, 310.47; k_r 2000 N/m, F0 20 N) with {args.noise_N} N noise"
    )
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from ankle import bench_sim

    cfg = _config(args)
    if args.target == "dynamics":
        print(bench_sim.bench_dynamics(cfg))
    elif args.target == "sensing":
        print(bench_sim.bench_sensing())
    elif args.target == "env":
        print(bench_sim.bench_env())
    elif args.target == "train":
        print(bench_sim.bench_train())
    else:
        from ankle.bench_deploy import bench_deploy

        print(bench_deploy(cfg))
    return 0



def build_parser() -> argparse.ArgumentParser:
    """The `ankle` parser: every command of the testbed, one builder each."""
    parser = argparse.ArgumentParser(
        prog="ankle",
        description="Semi-active prosthetic ankle testbed: simulate, calibrate, sense, train, deploy.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_simulate(sub)
    _add_train(sub)
    _add_compare(sub)
    _add_calibrate(sub)
    _add_gait(sub)
    _add_damper(sub)
    sensing_commands.add_parser(sub)
    sweep_commands.add_parser(sub)
    hardware_commands.add_parsers(sub)
    _add_bench(sub)
    return parser


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a controller over N strides; write CSV, JSON, PNG")
    add_config_args(p)
    p.add_argument(
        "--controller",
        default="feedforward",
        help="feedforward[:sensed] | rule-based | fixed:DEG | oracle | policy:BUNDLE_DIR",
    )
    p.add_argument("--strides", type=int, default=1, help="strides to run (default 1)")
    p.add_argument("--out", type=Path, default=Path("runs/simulate"), help="output directory")
    p.set_defaults(func=cmd_simulate)


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a damping policy with Stable-Baselines3 (resumable)")
    add_config_args(
        p, Path("configs/train/ppo.yaml"), "training YAML (default: %(default)s)", "total_timesteps=100000"
    )
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/train/ALGO-TIME)")
    p.add_argument(
        "--resume", type=Path, default=None, metavar="RUN_DIR", help="continue a run from its last checkpoint"
    )
    p.add_argument(
        "--seeds",
        default=None,
        metavar="SPEC",
        help="train one run per seed, e.g. 0-4 or 0,2,5, each in OUT/seed-N/ (one after another; "
        "--resume OUT continues them)",
    )
    p.set_defaults(func=cmd_train)


def _add_compare(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="run controllers on scenario sets; CSV, summary, plots")
    add_config_args(p)
    p.add_argument(
        "--controllers",
        type=name_list,
        default="feedforward,feedforward:sensed,rule-based,fixed:135,oracle",
        help="comma-separated: feedforward[:sensed], rule-based, fixed:DEG, oracle, "
        "policy:BUNDLE_DIR, policy:GLOB (several bundles as the training seeds of one "
        "method, e.g. policy:runs/x/seed-*/best) (default: %(default)s)",
    )
    p.add_argument(
        "--scenarios",
        type=name_list,
        default="nominal",
        help="comma-separated scenario sets in configs/scenarios/ or YAML paths (default: %(default)s)",
    )
    p.add_argument(
        "--group-by", default="condition",
        help="report a set's gait.conditions one by one (condition, default) or per subject (subject: "
        "each subject's conditions drawn per episode; docs/lab-files.md)",
    )
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument(
        "--first-seeds", type=int, default=None,
        help="run only the first N seeds of each set (summary.md says how many each row has)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="output directory")
    p.add_argument("--tensorboard", type=Path, default=None, help="also log to this TensorBoard dir")
    p.add_argument(
        "--cache", type=Path, default=None, metavar="DIR",
        help="keep each unit's result here and reuse it while its configuration, controller, "
        "seeds and code are unchanged (default: no cache)",
    )
    p.set_defaults(func=cmd_compare)


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit the feedforward schedule to the reference (scipy)")
    add_config_args(p)
    p.add_argument("--iterations", type=positive_int, default=40, help="evolution generations, >= 1")
    p.add_argument("--seed", type=non_negative_int, default=0, help="optimiser seed")
    p.add_argument(
        "--per-mode", action="store_true",
        help="calibrate the mode-aware baseline instead: a schedule and a centroid per mode class",
    )
    p.add_argument("--out", type=Path, default=Path("runs/calibrate"), help="output directory")
    p.set_defaults(func=cmd_calibrate)


def _add_gait(sub: argparse._SubParsersAction) -> None:
    gait = sub.add_parser("gait", help="gait datasets (docs/gait-datasets.md)").add_subparsers(
        dest="gait_command", required=True, metavar="TOOL"
    )
    p = gait.add_parser(
        "import", help="gait curves -> a dataset: CSVs one per quantity, OpenSim IK/ID results, or C3D "
        "(docs/gait-datasets.md, docs/lab-files.md)"
    )
    p.add_argument("--angle", type=Path, default=None, help="ankle angle CSV: gait_pct, a column per subject")
    p.add_argument("--moment", type=Path, default=None, help="ankle moment CSV, same columns")
    p.add_argument("--grf", type=Path, default=None,
                   help="vertical force: a CSV beside --angle (derived if absent), an OpenSim GRF .mot "
                   "beside --opensim-ik (its contacts give the events)")
    p.add_argument("--cop", type=Path, default=None, help="CoP along the foot CSV (optional)")
    p.add_argument("--meta", type=Path, default=None,
                   help="CSV: condition, body_mass_kg, stride_time_s, stance_pct or stance_fraction "
                   "[, walking_speed_m_s, stride_time_sd_s]")
    p.add_argument("--angle-unit", default=None,
                   help="deg | rad (CSV: default deg, a `unit` row overrides; lab files: file's or found)")
    p.add_argument("--moment-unit", default=None,
                   help="Nm_per_kg | Nm (CSV: default Nm_per_kg); lab files also Nmm, Nmm_per_kg (detected)")
    p.add_argument("--grf-unit", default="N", help="N | bw | pct_bw (default %(default)s)")
    p.add_argument(
        "--cop-unit", default="fraction", help="fraction | pct of foot length (default %(default)s)"
    )
    lab = p.add_argument_group("lab files (docs/lab-files.md)")
    lab.add_argument("--opensim-ik", type=Path, default=None, help="OpenSim inverse kinematics .mot")
    lab.add_argument("--opensim-id", type=Path, default=None, help="OpenSim inverse dynamics .sto")
    lab.add_argument("--c3d", type=Path, default=None, help="C3D with the lab model's outputs (extra: c3d)")
    lab.add_argument("--trials", type=Path, default=None,
                     help="CSV of trials: subject, trial, side, ik, id, grf | c3d, model | body_mass_kg, ...")
    lab.add_argument("--side", default="r", help="r | l (default %(default)s)")
    lab.add_argument("--subject", default="S01", help="subject name of the trial (default %(default)s)")
    lab.add_argument("--trial", default=None, help="trial name (default: the file's stem)")
    lab.add_argument("--model", type=Path, default=None, help="OpenSim .osim whose bodies give the body mass")
    lab.add_argument("--body-mass-kg", type=positive, default=None, help="body mass, kg")
    lab.add_argument("--events", type=Path, default=None, help="events CSV: time_s, event [, side]")
    lab.add_argument("--foot-strikes", default=None, help="foot strike times, s, comma-separated")
    lab.add_argument("--foot-offs", default=None, help="foot off times, s, comma-separated")
    lab.add_argument("--grf-column", default=None, help="this foot's vertical force in --grf (default found)")
    lab.add_argument("--grf-threshold-n", type=positive, default=20.0, help="contact at, N (default 20)")
    lab.add_argument("--c3d-events", default="c3d", help="c3d (EVENT section) | force-plates (default c3d)")
    lab.add_argument("--c3d-angle", default=None, help="angle point (default RAnkleAngles / LAnkleAngles)")
    lab.add_argument("--c3d-moment", default=None, help="moment point (default RAnkleMoment / LAnkleMoment)")
    lab.add_argument("--c3d-component", type=int, default=0, help="sagittal component 0 | 1 | 2 (default 0)")
    lab.add_argument("--angle-positive", default=None, help="dorsiflexion | plantarflexion (default: found)")
    lab.add_argument("--moment-positive", default=None, help="plantarflexor | dorsiflexor (default: found)")
    lab.add_argument("--moment-frame", default=None, help="internal | external (with --moment-positive)")
    lab.add_argument("--strides", default="mean", help="each (a condition per stride) | mean (default mean)")
    p.add_argument("--name", required=True, help="dataset name")
    p.add_argument("--source", required=True, help="where the data come from (citation)")
    p.add_argument("--licence", required=True, help="the data's licence")
    p.add_argument("--out", type=Path, required=True, help="dataset folder to write (new or empty)")
    p.set_defaults(func=cmd_gait_import)


def _add_damper(sub: argparse._SubParsersAction) -> None:
    damper = sub.add_parser("damper", help="damper characterisation tools").add_subparsers(
        dest="damper_command", required=True, metavar="TOOL"
    )
    p = damper.add_parser("fit", help="fit F0, k_r and b(phi) = A exp(k phi) + c to bench data")
    p.add_argument(
        "--data", type=Path, required=True, help="CSV: adjustment_deg, displacement_m, velocity_m_s, force_N"
    )
    p.add_argument(
        "--quasi-static-m-s",
        type=positive,
        default=1e-3,
        help="rows slower than this form the quasi-static test (default 1e-3)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/damper_fit"), help="output directory")
    p.set_defaults(func=cmd_damper_fit)

    p = damper.add_parser("example", help="write bench data generated from the paper's fit")
    p.add_argument("--out", type=Path, default=Path("runs/damper_bench.csv"), help="CSV to write")
    p.add_argument("--noise-N", type=non_negative, default=2.0, help="force noise SD (default 2 N)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.set_defaults(func=cmd_damper_example)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="speed benchmarks")
    p.add_argument(
        "target", choices=["dynamics", "sensing", "env", "train", "deploy"], help="what to measure"
    )
    add_config_args(p)
    p.set_defaults(func=cmd_bench)


def main(argv: list[str] | None = None) -> int:
    """The `ankle` entry point: one line and exit 2 for a usage or config error, never a
    traceback (ANKLE_DEBUG=1 shows one)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[..., int] = args.func
    try:
        if getattr(args, "sensing_command", None):
            return func(args, _config(args))
        return func(args)
    except ConfigError as exc:
        print(f"ankle: config error: {exc}", file=sys.stderr)
        return USAGE_ERROR
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"ankle: error: {exc}", file=sys.stderr)
        return USAGE_ERROR
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM where a command handles it (train)
        print("ankle: interrupted", file=sys.stderr)
        return 128 + int(getattr(exc, "signum", 2))  # the shell's status for the signal
    except Exception as exc:  # noqa: BLE001 - a user sees one line, never a traceback
        if os.environ.get("ANKLE_DEBUG"):
            raise
        print(
            f"ankle: internal error: {type(exc).__name__}: {str(exc)[:300]} "
            "(a bug: please report it with the command; ANKLE_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        return INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
