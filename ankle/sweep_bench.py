"""`ankle sweep bench`: trials per hour with 1, 2, ... worker processes on one storage (a
PostgreSQL study is the multi-machine case), measured in one run on the same sweep: for each
worker count a fresh study of the same trials, its workers started together, the wall time
from their start to the last one's exit (start-up included: that is what a sweep costs)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from optuna.trial import TrialState

from ankle.sweep import open_study
from ankle.sweep_config import load_sweep_config
from ankle.sweep_storage import worker_environment


@dataclass
class BenchRow:
    """One worker count's measurement."""

    workers: int
    trials: int
    wall_s: float
    mean_trial_s: float

    @property
    def trials_per_hour(self) -> float:
        return 3600.0 * self.trials / self.wall_s


def _ankle() -> str:
    return str(Path(sys.executable).with_name("ankle"))


def bench_workers(url: str, config: str, counts: list[int], trials: int | None, out: Path) -> list[BenchRow]:
    rows = []
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for n in counts:
        name = f"bench-{stamp}-{n}w"
        _, study, _ = open_study(url, name, load_sweep_config(config), trials)
        logs = out / name
        logs.mkdir(parents=True, exist_ok=True)
        start = time.monotonic()
        procs = []
        bare, env = worker_environment(url)  # a password goes by PGPASSWORD, not the command line
        for i in range(n):
            with (logs / f"worker-{i}.log").open("w") as f:
                cmd = [_ankle(), "sweep", "--storage", bare, "--study", name, "--out", str(logs / "runs")]
                procs.append(subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env))
        codes = [p.wait() for p in procs]
        wall = time.monotonic() - start
        if any(codes):
            raise RuntimeError(f"a worker of {name} exited with {codes}; see {logs}")
        done = [
            t for t in study.get_trials(deepcopy=False) if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
        ]
        mean = sum((t.datetime_complete - t.datetime_start).total_seconds() for t in done) / len(done)
        rows.append(BenchRow(n, len(done), wall, mean))
        print(
            f"{n} worker(s): {len(done)} trials in {wall:.0f} s = {rows[-1].trials_per_hour:.1f} trials/h "
            f"(a trial {mean:.0f} s on average)",
            flush=True,
        )
    return rows


def format_rows(rows: list[BenchRow], url: str) -> str:
    kind = url.split(":", 1)[0]
    lines = [f"trials per hour on one {kind} study, {os.cpu_count()} CPUs:"]
    base = rows[0].trials_per_hour
    for r in rows:
        lines.append(
            f"  {r.workers} worker(s): {r.trials_per_hour:6.1f} trials/h ({r.trials} trials, "
            f"{r.wall_s:.0f} s wall, {r.mean_trial_s:.0f} s per trial, x{r.trials_per_hour / base:.2f})"
        )
    return "\n".join(lines)
