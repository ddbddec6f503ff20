"""`ankle sweep ...`: a worker on a study (created from a sweep YAML if new) and its report."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ankle.arguments import positive_int, positive_int_list
from configs.schema import ConfigError

NEEDS_EXTRA = "ankle sweep needs Optuna: pip install '.[sweep]' (psycopg too, for PostgreSQL)"


def _needs(args: argparse.Namespace, *names: str) -> None:
    for name in names:
        if getattr(args, name) is None:
            raise ConfigError(f"--{name} is needed (see ankle sweep --help)")


def _warn_if_password(url: str) -> None:
    """One line once the storage is open (an error stays the only line): a password on the
    command line is readable by every user of the machine."""
    from ankle.sweep_storage import split_password

    if split_password(url)[1] is not None:
        print(
            "ankle: --storage carries a password, which every user of this machine can read on "
            "the command line; use PGPASSWORD or ~/.pgpass instead (docs/sweeps.md)",
            file=sys.stderr,
        )


def _optuna() -> None:
    try:
        import optuna
    except ImportError:
        raise ConfigError(NEEDS_EXTRA) from None
    import warnings

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # Heartbeats, retries and the matplotlib plots are marked experimental; the sweep relies on them.
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def report_hint(storage: str, study: str, out: Path) -> str:
    """The closing line: the report command for this very study, ready to paste (the password,
    if the URL holds one, left out)."""
    from ankle.sweep_storage import redacted

    shown = redacted(storage)
    command = shlex.join(["ankle", "sweep", "report", "--storage", shown, "--study", study,
                          "--out", str(out / "report")])
    secret = " (put the password back in place of ***)" if shown != storage else ""
    return f"run directories in {out}; report: {command}{secret}"


def cmd_sweep(args: argparse.Namespace) -> int:
    _needs(args, "storage", "study")
    _optuna()
    from ankle.sweep import Worker, open_study, progress_line
    from ankle.sweep_config import load_sweep_config

    given = load_sweep_config(args.config) if args.config is not None else None
    storage, study, sweep = open_study(args.storage, args.study, given, args.trials)
    _warn_if_password(args.storage)
    out = args.out or Path("runs/sweeps") / args.study
    worker = Worker(storage, study, sweep, out, last_progress_line=progress_line(study, sweep))
    print(worker.last_progress_line)
    worker.run(args.max_trials)
    final = progress_line(study, sweep)
    if final != worker.last_progress_line:  # the study moved on since this worker last said
        print(final)
    print(report_hint(args.storage, args.study, out))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    _needs(args, "storage", "study")
    _optuna()
    from ankle.sweep_report import write_report
    from ankle.sweep_storage import load_study, open_storage

    study = load_study(open_storage(args.storage, existing=True), args.study, args.storage)
    _warn_if_password(args.storage)
    print(write_report(study, args.out, args.tensorboard))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    _needs(args, "storage")
    _optuna()
    from ankle.sweep_bench import bench_workers, format_rows

    rows = bench_workers(args.storage, args.config, args.workers, args.trials, args.out)
    _warn_if_password(args.storage)
    print(format_rows(rows, args.storage))
    return 0


def _storage_args(p: argparse.ArgumentParser, study: bool = True) -> None:
    p.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="postgresql://USER@HOST:PORT/DB (many machines; the password from PGPASSWORD or ~/.pgpass), "
        "sqlite:///PATH.db or journal:PATH",
    )
    if study:
        p.add_argument("--study", default=None, metavar="NAME", help="the study's name")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="Optuna sweep over training runs: one worker on a shared study (any number may join)",
        description="Work on a study: create it from --config (its trials are queued) or join it; "
        "take queued trials until none is left. `ankle sweep report` summarises a study.",
    )
    p.add_argument(
        "--config",
        default=None,
        help="sweep YAML (configs/sweeps/NAME.yaml or a shipped name); needed to create",
    )
    _storage_args(p)
    p.add_argument("--trials", type=positive_int, help="the study's size when creating it (default: YAML's)")
    p.add_argument("--max-trials", type=positive_int, help="this worker stops after this many trials")
    p.add_argument("--out", type=Path, default=None, help="trial run directories (default runs/sweeps/STUDY)")
    p.set_defaults(func=cmd_sweep)
    tools = p.add_subparsers(dest="sweep_command", metavar="report|bench")
    report = tools.add_parser(
        "report", help="best trials, importances, plots, best bundle; optionally TensorBoard HParams"
    )
    _storage_args(report)
    report.add_argument("--out", type=Path, default=Path("runs/sweep_report"), help="output directory")
    report.add_argument(
        "--tensorboard", type=Path, default=None, help="also write every trial to this TensorBoard dir"
    )
    report.set_defaults(func=cmd_report)
    bench = tools.add_parser(
        "bench", help="trials per hour with 1, 2, ... workers on one study (fresh studies)"
    )
    _storage_args(bench, study=False)
    bench.add_argument("--config", default="bench", help="sweep YAML (default: %(default)s)")
    bench.add_argument(
        "--workers",
        type=positive_int_list("worker counts", "1,2"),
        default="1,2",
        help="worker counts, measured in turn (default: %(default)s)",
    )
    bench.add_argument(
        "--trials", type=positive_int, default=None, help="trials per measurement (default: the YAML's)"
    )
    bench.add_argument("--out", type=Path, default=Path("runs/sweep_bench"), help="worker logs and run dirs")
    bench.set_defaults(func=cmd_bench)
