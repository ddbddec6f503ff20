"""`ankle sensing ...`: synthesise, train, evaluate, validate across sessions, walk with drift,
and classify plantar-force data."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from agents.project_config import ProjectConfig
from ankle.arguments import (
    DEFAULTS,
    add_config_args,
    hidden_widths,
    integer,
    non_negative,
    non_negative_int,
    positive,
    positive_int,
)
from ankle.sensing_protocols import PROTOCOLS
from sensing.datasets import Dataset
from sensing.sensing_config import ForceModelRecipe


def cmd_synth(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from ankle.sensing_protocols import synth_dataset
    from sensing.datasets import write_csv

    ds = synth_dataset(cfg, args.protocol, args.module, args.strides, args.seed)
    write_csv(ds, args.out)
    print(
        f"wrote {args.out}: {len(ds)} samples ({args.protocol}, {args.module}foot module), "
        f"force 0..{ds.force_N.max():.0f} N, 15 channels"
    )
    return 0


def _recipe(args: argparse.Namespace, cfg: ProjectConfig) -> ForceModelRecipe:
    """`sensing.force_model` (the paper's), or the named `--recipe`, then the options on top."""
    recipes = cfg.sensing.recipes
    if args.recipe is not None and args.recipe not in recipes:
        raise ValueError(f"--recipe {args.recipe!r}: no such recipe; allowed: {', '.join(sorted(recipes))}")
    recipe = (cfg.sensing.force_model if args.recipe is None else recipes[args.recipe]).model_copy(deep=True)
    if args.hidden:
        recipe.hidden = args.hidden
    if args.epochs is not None:
        recipe.epochs = args.epochs
    if args.tare:
        recipe.tare = True
    if args.history is not None:
        recipe.history = args.history
    if args.seed is not None:
        recipe.seed = args.seed
    return recipe


def _describe(recipe: ForceModelRecipe) -> str:
    frames = f"{recipe.history + 1} frames x 15" if recipe.history else "15"
    return (
        f"MLP {frames} -> {' -> '.join(map(str, recipe.hidden))} -> 1, {recipe.epochs} epochs, "
        f"Adam {recipe.learning_rate:g}, split {'/'.join(f'{v:g}' for v in recipe.split)}, "
        f"tare {'on' if recipe.tare else 'off'}"
    )


def cmd_train(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from sensing.datasets import load
    from sensing.force_model import save_model, train_force_model

    ds = Dataset.concatenate([load(p) for p in args.data])
    recipe = _recipe(args, cfg)
    print(f"training {_describe(recipe)} on {len(ds)} samples")
    model, report, _ = train_force_model(ds, recipe, progress=True)
    model.metadata["data"] = [str(p) for p in args.data]
    save_model(model, args.out)
    unit = ds.force_unit
    print(
        f"validation MSE {report.validation_mse:.2f} {unit}^2 (RMSE {report.validation_rmse:.2f} {unit}), "
        f"test MAE {report.test_mae:.2f} {unit}; {report.seconds:.1f} s; saved {args.out}"
    )
    return 0


def cmd_eval(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from agents.plots import force_estimate_figure, save
    from sensing.datasets import load
    from sensing.force_model import NumpyMLP, error_figures, predict

    model = NumpyMLP.load(args.model)
    ds = load(args.data)
    if model.force_unit != ds.force_unit:
        raise ValueError(
            f"--data {args.data}: force in {ds.force_unit!r}, but --model {args.model} was trained in "
            f"{model.force_unit!r}; evaluate on data in the model's unit"
        )
    estimate = predict(model, ds)
    full_scale = args.full_scale or float(np.max(np.abs(ds.force_N)))
    fig = error_figures(estimate, ds.force_N, full_scale)
    out = args.out or Path(args.model) / f"eval_{Path(args.data).stem}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    save(force_estimate_figure(ds.time_s, ds.force_N, estimate, fig, ds.force_unit), out)
    scale_from = "--full-scale" if args.full_scale else "the data's peak"
    print(
        f"RMSE {fig['rmse']:.2f} {ds.force_unit}, MAE {fig['mae']:.2f} {ds.force_unit}, "
        f"{fig['rmse_pct_full_scale']:.2f} % of full scale ({full_scale:.0f} {ds.force_unit}, "
        f"{scale_from}); plot {out}"
    )
    return 0


def cmd_loso(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from ankle.sensing_protocols import leave_one_session_out
    from sensing.datasets import eflesh_recordings, load

    paths = args.data or eflesh_recordings()
    sessions = {Path(p).name: load(p) for p in paths}
    units = {ds.force_unit for ds in sessions.values()}
    if len(units) > 1:
        raise ValueError(f"--data: sessions in different force units {sorted(units)}")
    recipe = _recipe(args, cfg)
    print(f"leave-one-session-out over {len(sessions)} sessions: {_describe(recipe)}")
    rows = leave_one_session_out(sessions, recipe)
    unit = units.pop()
    for r in rows:
        print(
            f"  held out {r.name}: RMSE {r.rmse:.1f} {unit}, MAE {r.mae:.1f} {unit}, "
            f"{r.rmse_pct_full_scale:.2f} % FS (validation inside the training session "
            f"{r.validation_pct_full_scale:.2f} % FS)"
        )
    pct = np.array([r.rmse_pct_full_scale for r in rows])
    val = np.mean([r.validation_pct_full_scale for r in rows])
    print(
        f"mean {pct.mean():.2f} % FS, SD {pct.std(ddof=1):.2f}, range {pct.min():.2f}..{pct.max():.2f}; "
        f"validation mean {val:.2f} % FS (choose recipes by this, never by the held-out figures)"
    )
    return 0


def cmd_walk(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from agents.plots import save, walk_figure
    from ankle.sensing_protocols import walk, walk_foot
    from envs.force_sensing import default_force_models

    model_dir = args.models or default_force_models(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    foot = walk_foot(cfg.sensing.foot, args.drift_uT_per_s, args.temperature_swing_degC, args.creep_fraction)
    result = walk(cfg, Path(model_dir), foot, args.strides, args.seed, not args.no_temperature)
    n = min(20, args.strides // 2) or 1
    for name, rmse, agree in (
        ("re-zeroing in swing", result.rmse_rezero_N, result.stance_agreement_rezero),
        ("tare only", result.rmse_fixed_N, result.stance_agreement_fixed),
    ):
        first, last = np.sqrt(np.mean(rmse[:n] ** 2)), np.sqrt(np.mean(rmse[-n:] ** 2))
        print(
            f"{name:>20}: force RMSE first {n} strides {first:.2f} N, last {n} {last:.2f} N "
            f"(x{last / first:.2f}); stance labels agree on {100 * agree:.2f} % of steps"
        )
    print(f"pipeline {result.us_per_frame:.1f} us per frame (with re-zeroing, this run)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        save(walk_figure(result.rmse_rezero_N, result.rmse_fixed_N, foot), args.out)
        print(f"plot {args.out}")
    return 0


# A plantar force per module above this is no reading of a person: about five body weights
# of a 120 kg wearer (running peaks are 2.5-3).
PLAUSIBLE_MAX_FORCE_N = 6000.0


def plantar_force_N(text: str) -> float:
    """A finite force >= 0 in newtons, within PLAUSIBLE_MAX_FORCE_N."""
    value = non_negative(text)
    if value > PLAUSIBLE_MAX_FORCE_N:
        raise argparse.ArgumentTypeError(
            f"{text} N: above {PLAUSIBLE_MAX_FORCE_N:g} N, more than any foot module carries; forces are in N"
        )
    return value


def cmd_events(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from agents.scenario_runs import load_scenario
    from ankle.gait_events_bench import event_benchmark, level_verdict, perturbed_feet, write_results

    scenario = load_scenario(args.scenario)
    feet = perturbed_feet(cfg.sensing.foot, args.perturbations)
    if args.only:
        unknown = [n for n in args.only if n not in feet]
        if unknown:
            raise ValueError(f"--only {unknown[0]!r}: no such perturbation; allowed: {', '.join(feet)}")
        feet = {n: feet[n] for n in args.only}
    seeds = scenario.seed_list[: args.seeds] if args.seeds else None
    results = event_benchmark(cfg, scenario.per_condition(), feet, seeds, args.strides or scenario.strides)
    for name, groups in results.items():
        print(f"{name}: {level_verdict(groups, args.level)}")
        for group, s in groups.items():
            hs, ff, ho, to = (s[e] for e in ("heel_strike", "foot_flat", "heel_off", "toe_off"))
            print(
                f"  {group:>20}: heel strike {hs['median_abs_ms']:5.1f} / {hs['p95_abs_ms']:5.1f} ms, "
                f"foot-flat {ff['median_abs_ms']:5.1f}, heel-off {ho['median_abs_ms']:5.1f}, "
                f"toe-off {to['median_abs_ms']:5.1f} (median / p95 |error|); phase "
                f"{s['phase_median_abs_pct']:.2f} %; stance agree {s['stance_agreement_pct']:.1f} %; "
                f"false strikes {s['false_strikes']}"
            )
    if args.out:
        write_results(args.out, results, " ".join(["ankle", *sys.argv[1:]]), args.level)
        print(f"wrote {args.out}/events.csv, summary.md, events.png")
    return 0


def cmd_modes(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from agents.atomic_dir import write_file
    from agents.mode_aware import mode_confusion
    from agents.registry import make_controller
    from agents.scenario_runs import load_scenario, scenario_batch
    from ankle.mode_report import confusion_csv, confusion_lines

    scenario = load_scenario(args.scenario)
    if scenario.walk_config is None:
        raise ValueError(
            f"--scenario {args.scenario}: not a walk set; the modes need walks (e.g. walks-held-out)"
        )
    controller = make_controller("mode-aware", cfg)
    seeds = scenario.seed_list[: args.seeds] if args.seeds else None
    table = mode_confusion(scenario_batch(cfg, scenario, seeds), controller, scenario.strides)
    classes = cfg.controllers.mode_aware.classes
    lines = confusion_lines(table, {name: c.mode for name, c in classes.items()})
    print("\n".join(lines))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        write_file(args.out / "modes.csv", confusion_csv(table))
        command = " ".join(["ankle", *sys.argv[1:]])
        write_file(args.out / "summary.md", f"Command: `{command}`\n\n" + "\n".join(lines) + "\n")
        print(f"wrote {args.out}/modes.csv, summary.md")
    return 0


def cmd_classify(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from sensing.stance import Stance, classify

    stance = Stance(int(classify(args.rear, args.fore, cfg.sensing.stance)))
    print(stance.label)
    total, contact = args.rear + args.fore, cfg.sensing.stance.contact_N
    if stance == Stance.NO_CONTACT and total > 0.0:
        print(
            f"classify: the total {total:g} N is below sensing.stance.contact_N ({contact:g} N), so no "
            f"contact; the forces are in N (were they in kN? {total:g} kN is {1e3 * total:g} N)",
            file=sys.stderr,
        )
    return 0


def history_frames(text: str) -> int:
    """An integer 0..MAX_HISTORY: previous frames a model reads beside the present one."""
    from sensing.sensing_config import MAX_HISTORY

    value = integer(text)
    if not 0 <= value <= MAX_HISTORY:
        raise argparse.ArgumentTypeError(f"{value} must be within 0..{MAX_HISTORY}")
    return value


def _recipe_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--recipe",
        help="a named recipe of sensing.recipes: paper, cross-session (default: sensing.force_model)",
    )
    p.add_argument("--hidden", type=hidden_widths, help="hidden widths, e.g. 64,32 (default: the recipe's)")
    p.add_argument("--epochs", type=positive_int, help="epochs, >= 1 (default: the recipe's)")
    p.add_argument(
        "--tare",
        action="store_true",
        help="inputs relative to each session's unloaded field (samples labelled 0)",
    )
    p.add_argument(
        "--history",
        type=history_frames,
        help="previous frames stacked as inputs, a causal window (default: the recipe's)",
    )
    p.add_argument(
        "--seed", type=non_negative_int, help="seed of the split and the weights (default: the recipe's)"
    )


def add_parser(sub: argparse._SubParsersAction) -> None:
    """`ankle sensing TOOL`: one builder per tool."""
    sensing = sub.add_parser(
        "sensing", help="plantar-force sensing: synth, train, eval, loso, walk, events, modes, classify"
    )
    tools = sensing.add_subparsers(dest="sensing_command", required=True, metavar="TOOL")
    _add_synth(tools)
    _add_train(tools)
    _add_eval(tools)
    _add_loso(tools)
    _add_walk(tools)
    _add_events(tools)
    _add_modes(tools)
    _add_classify(tools)


def _add_synth(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser("synth", help="simulate a labelled magnetometer dataset", formatter_class=DEFAULTS)
    add_config_args(p)
    p.add_argument("--protocol", choices=PROTOCOLS, required=True, help="loading protocol")
    p.add_argument("--module", choices=("rear", "fore"), default="rear", help="gait protocol only")
    p.add_argument("--strides", type=positive_int, default=20, help="gait protocol: strides to walk")
    p.add_argument("--seed", type=non_negative_int, default=0, help="session seed (offsets, noise, drift)")
    p.add_argument("--out", type=Path, required=True, help="CSV to write")
    p.set_defaults(func=cmd_synth)


def _add_train(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "train", help="train the force MLP (paper recipe by default)", formatter_class=DEFAULTS
    )
    add_config_args(p)
    p.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        help="dataset CSVs or eFlesh recording folders (each one session)",
    )
    p.add_argument("--out", type=Path, required=True, help="model directory to write")
    _recipe_args(p)
    p.set_defaults(func=cmd_train)


def _add_eval(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "eval", help="RMSE, MAE, %% of full scale and a plot on a dataset", formatter_class=DEFAULTS
    )
    add_config_args(p)
    p.add_argument(
        "--model",
        type=Path,
        required=True,
        help="model directory (weights.npz, metadata.json) from `ankle sensing train`",
    )
    p.add_argument("--data", type=Path, required=True, help="dataset CSV or eFlesh recording folder")
    p.add_argument("--full-scale", type=positive, help="full scale for %% FS (default: data's peak)")
    p.add_argument("--out", type=Path, help="PNG to write (default MODEL/eval_<data name>.png)")
    p.set_defaults(func=cmd_eval)


def _add_loso(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "loso", help="leave-one-session-out validation of a recipe, per session", formatter_class=DEFAULTS
    )
    add_config_args(p)
    p.add_argument(
        "--data",
        type=Path,
        nargs="+",
        default=None,
        help="sessions (CSVs or eFlesh folders; default: the shipped eFlesh recordings)",
    )
    _recipe_args(p)
    p.set_defaults(func=cmd_loso)


def _add_walk(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "walk",
        help="gait-protocol walk with drift: re-zeroing in swing against a tare only",
        formatter_class=DEFAULTS,
    )
    add_config_args(p)
    p.add_argument("--strides", type=positive_int, default=200, help="strides in the one session")
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the gait and of the sensor session"
    )
    p.add_argument("--drift-uT-per-s", type=non_negative, default=0.5, help="steady drift SD over channels")
    p.add_argument(
        "--temperature-swing-degC", type=non_negative, default=5.0, help="temperature swing amplitude"
    )
    p.add_argument(
        "--creep-fraction", type=non_negative, default=0.02, help="lattice creep under sustained load"
    )
    p.add_argument(
        "--no-temperature", action="store_true", help="frames without the chips' temperature (no correction)"
    )
    p.add_argument(
        "--models",
        type=Path,
        default=None,
        help="dir with rear/ and fore/ (default: the simulated foot's, trained once if missing)",
    )
    p.add_argument("--out", type=Path, default=None, help="PNG of the per-stride force RMSE")
    p.set_defaults(func=cmd_walk)


def _add_events(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "events",
        help="gait-event and phase benchmark per mode under sensing perturbations",
        formatter_class=DEFAULTS,
    )
    add_config_args(p)
    p.add_argument(
        "--scenario", default="walks-events", help="scenario set (name or YAML); its modes are the groups"
    )
    p.add_argument("--seeds", type=positive_int, default=None, help="the set's first N seeds (default: all)")
    p.add_argument("--strides", type=positive_int, default=None, help="strides per seed (default: the set's)")
    p.add_argument(
        "--perturbations", type=Path, default=None,
        help="YAML of named sensing.foot patches (default: the shipped sensing_perturbations.yaml)",
    )
    p.add_argument("--only", nargs="+", default=None, help="run only these perturbations")
    p.add_argument("--level", default="level", help="the group the heel-strike target is checked on")
    p.add_argument("--out", type=Path, default=None, help="directory for events.csv, summary.md, events.png")
    p.set_defaults(func=cmd_events)


def _add_modes(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "modes", help="the mode-aware baseline's mode estimates on walks against the truth",
        formatter_class=DEFAULTS,
    )
    add_config_args(p)
    p.add_argument("--scenario", default="walks-held-out", help="a walk scenario set (name or YAML)")
    p.add_argument("--seeds", type=positive_int, default=None, help="the set's first N seeds (default: all)")
    p.add_argument("--out", type=Path, default=None, help="directory for modes.csv and summary.md")
    p.set_defaults(func=cmd_modes)


def _add_classify(tools: argparse._SubParsersAction) -> None:
    p = tools.add_parser(
        "classify", help="stance label of a rearfoot/forefoot force pair", formatter_class=DEFAULTS
    )
    add_config_args(p)
    help_n = f"force, N (finite, 0..{PLAUSIBLE_MAX_FORCE_N:g})"
    p.add_argument("--rear", type=plantar_force_N, required=True, help=f"rearfoot {help_n}")
    p.add_argument("--fore", type=plantar_force_N, required=True, help=f"forefoot {help_n}")
    p.set_defaults(func=cmd_classify)
