"""`ankle sensing ...`: synthesise, train, evaluate and classify plantar-force data."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agents.config import ProjectConfig
from sensing.datasets import Dataset

PROTOCOLS = ("instron", "cyclic", "gait")


def synth_dataset(cfg: ProjectConfig, protocol: str, module: str, strides: int, seed: int) -> Dataset:
    """A labelled dataset from the magnetometer simulator under one loading protocol."""
    from sensing.datasets import cyclic_force_profile, instron_force_profile, synthesize

    rate = cfg.sensing.sample_rate_hz
    if protocol == "instron":
        forces = instron_force_profile(rate_hz=rate)[:, None]
    elif protocol == "cyclic":
        forces = cyclic_force_profile(rate_hz=rate)[:, None]
    else:
        forces = gait_forces(cfg, strides, seed, rate)
    channels = synthesize(forces, cfg.sensing.foot, rate, seed)
    k = 0 if module == "rear" or forces.shape[1] == 1 else 1
    n = channels.shape[1] // forces.shape[1]
    t = np.arange(forces.shape[0]) / rate
    return Dataset(t, forces[:, k], channels[:, k * n : (k + 1) * n])


def gait_forces(cfg: ProjectConfig, strides: int, seed: int, rate_hz: float) -> np.ndarray:
    """(T, 2) rearfoot and forefoot forces of consecutive strides from the gait model."""
    from envs.gait import PCT_GRID, GaitModel

    gait = GaitModel(cfg.gait)
    rng = np.random.default_rng(seed)
    parts = []
    for _ in range(strides):
        s = gait.sample_stride(rng)
        pct = 100.0 * np.arange(int(s.duration_s * rate_hz)) / (s.duration_s * rate_hz)
        parts.append(np.column_stack([np.interp(pct, PCT_GRID, s.force_rear_N),
                                      np.interp(pct, PCT_GRID, s.force_fore_N)]))
    return np.concatenate(parts)


def cmd_synth(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from sensing.datasets import write_csv

    ds = synth_dataset(cfg, args.protocol, args.module, args.strides, args.seed)
    write_csv(ds, args.out)
    print(f"wrote {args.out}: {len(ds)} samples ({args.protocol}, {args.module}foot module), "
          f"force 0..{ds.force_N.max():.0f} N, 15 channels")
    return 0


def _recipe(args: argparse.Namespace, cfg: ProjectConfig):  # noqa: ANN202
    recipe = cfg.sensing.force_model.model_copy()
    if args.hidden:
        recipe.hidden = [int(v) for v in args.hidden.split(",")]
    if args.epochs:
        recipe.epochs = args.epochs
    if args.baseline_subtraction:
        recipe.baseline_subtraction = True
    return recipe


def cmd_train(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from sensing.datasets import load
    from sensing.force_model import save_model, train_force_model

    ds = Dataset.concatenate([load(p) for p in args.data])
    recipe = _recipe(args, cfg)
    print(f"training MLP 15 -> {' -> '.join(map(str, recipe.hidden))} -> 1 on {len(ds)} samples "
          f"({recipe.epochs} epochs, Adam {recipe.learning_rate:g}, baseline subtraction "
          f"{'on' if recipe.baseline_subtraction else 'off'})")
    model, report, _ = train_force_model(ds, recipe, progress=True)
    model.metadata["data"] = [str(p) for p in args.data]
    save_model(model, args.out)
    unit = ds.force_unit
    print(f"validation MSE {report.validation_mse:.2f} {unit}^2 (RMSE {report.validation_rmse:.2f} {unit}), "
          f"test MAE {report.test_mae:.2f} {unit}; {report.seconds:.1f} s; saved {args.out}")
    return 0


def cmd_eval(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from agents.plots import force_estimate_figure, save
    from sensing.datasets import load
    from sensing.force_model import NumpyMLP, error_figures, predict

    model = NumpyMLP.load(args.model)
    ds = load(args.data)
    estimate = predict(model, ds)
    full_scale = args.full_scale or float(np.max(np.abs(ds.force_N)))
    fig = error_figures(estimate, ds.force_N, full_scale)
    out = args.out or Path(args.model) / "eval.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    save(force_estimate_figure(ds.time_s, ds.force_N, estimate, fig, ds.force_unit), out)
    print(f"RMSE {fig['rmse']:.2f} {ds.force_unit}, MAE {fig['mae']:.2f} {ds.force_unit}, "
          f"{fig['rmse_pct_full_scale']:.2f} % of full scale ({full_scale:.0f}); plot {out}")
    return 0


def cmd_classify(args: argparse.Namespace, cfg: ProjectConfig) -> int:
    from sensing.stance import Stance, classify

    print(Stance(int(classify(args.fore, args.rear, cfg.sensing.stance))).label)
    return 0


def add_parser(sub: argparse._SubParsersAction, add_config: Callable) -> None:
    sensing = sub.add_parser("sensing", help="plantar-force sensing: synth, train, eval, classify")
    tools = sensing.add_subparsers(dest="sensing_command", required=True, metavar="TOOL")

    p = tools.add_parser("synth", help="simulate a labelled magnetometer dataset")
    add_config(p)
    p.add_argument("--protocol", choices=PROTOCOLS, required=True)
    p.add_argument("--module", choices=("rear", "fore"), default="rear", help="gait protocol only")
    p.add_argument("--strides", type=int, default=20, help="gait protocol: strides to walk")
    p.add_argument("--seed", type=int, default=0, help="session seed (offsets, noise, drift)")
    p.add_argument("--out", type=Path, required=True, help="CSV to write")
    p.set_defaults(func=cmd_synth)

    p = tools.add_parser("train", help="train the force MLP (paper recipe by default)")
    add_config(p)
    p.add_argument("--data", type=Path, nargs="+", required=True,
                   help="dataset CSVs or eFlesh recording folders (each one session)")
    p.add_argument("--out", type=Path, required=True, help="model directory to write")
    p.add_argument("--hidden", help="hidden widths, e.g. 64,32 (default: the recipe's)")
    p.add_argument("--epochs", type=int, help="epochs (default: the recipe's)")
    p.add_argument("--baseline-subtraction", action="store_true",
                   help="subtract each session's unloaded field (an option, not the paper's)")
    p.set_defaults(func=cmd_train)

    p = tools.add_parser("eval", help="RMSE, MAE, %% of full scale and a plot on a dataset")
    add_config(p)
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--full-scale", type=float, help="full scale for %% FS (default: data's peak)")
    p.add_argument("--out", type=Path, help="PNG to write (default MODEL/eval.png)")
    p.set_defaults(func=cmd_eval)

    p = tools.add_parser("classify", help="stance label of a forefoot/rearfoot force pair")
    add_config(p)
    p.add_argument("--fore", type=float, required=True, help="forefoot force, N")
    p.add_argument("--rear", type=float, required=True, help="rearfoot force, N")
    p.set_defaults(func=cmd_classify)
