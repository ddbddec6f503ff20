"""`ankle bench ...`: speed measurements printed as tables (long ones stay out of the tests)."""

from __future__ import annotations

import time

import numpy as np

from agents.config import ProjectConfig
from agents.controllers import FeedforwardController
from agents.rollout import run_strides
from envs.simulator import AnkleBatch


def _best_of(fn, repeats: int) -> float:  # noqa: ANN001
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_dynamics(cfg: ProjectConfig, repeats: int = 5) -> str:
    """Integrator sub-steps per second (one ankle and a batch) and the cost of one stride."""
    lines = []
    for n in (1, 256):
        batch = AnkleBatch(cfg.dynamics(), n_envs=n)
        batch.reset(seeds=list(range(n)))
        command = np.zeros(n)
        steps = 2000 if n == 1 else 200
        batch.step(command)  # compile outside the timing

        def run(batch: AnkleBatch = batch, steps: int = steps, command: np.ndarray = command) -> None:
            for _ in range(steps):
                batch.step(command)

        seconds = _best_of(run, repeats)
        rate = steps * n * batch.n_sub / seconds
        lines.append(
            f"batch of {n:4d}: {rate:12,.0f} integrator steps/s  "
            f"({steps * n / seconds:10,.0f} control steps/s)"
        )
    batch = AnkleBatch(cfg.dynamics(), n_envs=1)
    controller = FeedforwardController(batch.damper, cfg.controllers.feedforward)

    def one_stride() -> None:
        batch.reset(seeds=[0])
        run_strides(batch, controller, 1)

    one_stride()
    stride_s = _best_of(one_stride, repeats)
    lines.append(
        f"one stride of the paper's simulation (feedforward, recorded): {stride_s * 1e3:.2f} ms"
    )
    return "\n".join(lines)
