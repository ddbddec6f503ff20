"""A soft real-time loop at a fixed rate: measures every cycle, counts overruns, and stops
cleanly on SIGINT or SIGTERM (the handlers are restored afterwards)."""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class LoopStats:
    period_s: float
    cycles: int = 0
    overruns: int = 0  # cycles whose work ran past the next deadline
    work_s: list[float] = field(default_factory=list)
    start_jitter_s: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, float]:
        work = np.array(self.work_s) if self.work_s else np.zeros(1)
        jitter = np.abs(np.array(self.start_jitter_s)) if self.start_jitter_s else np.zeros(1)
        on_time = 1.0 - self.overruns / max(self.cycles, 1)
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "on_time_fraction": on_time,
            "work_p50_ms": 1e3 * float(np.percentile(work, 50)),
            "work_p99_ms": 1e3 * float(np.percentile(work, 99)),
            "work_max_ms": 1e3 * float(work.max()),
            "start_jitter_p99_ms": 1e3 * float(np.percentile(jitter, 99)),
        }


class FixedRateLoop:
    """`run(step)` calls step(cycle_index, now_s) every period until `stop()` or a signal."""

    def __init__(self, rate_hz: float, duration_s: float | None = None) -> None:
        self.period_s = 1.0 / rate_hz
        self.duration_s = duration_s
        self.stats = LoopStats(self.period_s)
        self.stopping = False
        self.stop_reason = ""

    def stop(self, reason: str = "stopped") -> None:
        self.stopping = True
        self.stop_reason = self.stop_reason or reason

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.stop(signal.Signals(signum).name)

    def run(self, step) -> LoopStats:  # noqa: ANN001 - Callable[[int, float], None]
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            t0 = time.perf_counter()
            deadline = t0
            k = 0
            while not self.stopping:
                now = time.perf_counter()
                if self.duration_s is not None and now - t0 >= self.duration_s:
                    self.stop("duration reached")
                    break
                self.stats.start_jitter_s.append(now - deadline)
                step(k, now - t0)
                done = time.perf_counter()
                self.stats.work_s.append(done - now)
                self.stats.cycles += 1
                k += 1
                deadline += self.period_s
                if done > deadline:
                    self.stats.overruns += 1
                    deadline = done  # no burst of catch-up cycles after a stall
                else:
                    time.sleep(max(0.0, deadline - time.perf_counter()))
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
        return self.stats
