"""The control loop: a cycle runs as soon as a sensor frame arrives, and at the latest one
period after the previous cycle (the tick), so a stalled stream still gets cycles that let
the watchdog act. Every cycle is timed; SIGINT and SIGTERM stop it cleanly (the handlers are
restored afterwards).

Waiting is one `select` on the sensor link's descriptor with the deadline as its timeout, so
a frame is handled within the wake-up latency of the OS, not at the next tick.

The loop runs on a frozen heap (`steady_heap`): everything built before it (modules, models,
configuration) is moved out of the garbage collector's reach, so that a full collection, which
otherwise walks that whole heap (26-28 ms over the deployer's 131 k objects, half the
watchdog), scans only what the loop itself keeps.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import select
import signal
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

# A tick is missed when its cycle starts this share of a period after the deadline.
MISS_FRACTION = 0.5
# After a cycle woken by a frame, the tick waits this share of a period longer, so that a frame
# coming at the tick's own rate but a little late does not lose its cycle to the tick.
FRAME_GRACE = 0.5


@dataclass
class LoopStats:
    """Per-cycle timing of a run: work time, lateness of ticks, and what woke each cycle."""

    period_s: float
    cycles: int = 0
    frame_cycles: int = 0  # cycles woken by a sensor frame
    tick_cycles: int = 0  # cycles run at the deadline (no frame came within a period)
    misses: int = 0  # ticks that started more than MISS_FRACTION of a period late
    work_s: list[float] = field(default_factory=list)
    tick_lateness_s: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, float]:
        work = np.array(self.work_s) if self.work_s else np.zeros(1)
        late = np.array(self.tick_lateness_s) if self.tick_lateness_s else np.zeros(1)
        return {
            "cycles": self.cycles,
            "frame_cycles": self.frame_cycles,
            "tick_cycles": self.tick_cycles,
            "misses": self.misses,
            "on_time_fraction": 1.0 - self.misses / max(self.cycles, 1),
            "work_p50_ms": 1e3 * float(np.percentile(work, 50)),
            "work_p99_ms": 1e3 * float(np.percentile(work, 99)),
            "work_max_ms": 1e3 * float(work.max()),
            "tick_lateness_p50_ms": 1e3 * float(np.percentile(late, 50)),
            "tick_lateness_p99_ms": 1e3 * float(np.percentile(late, 99)),
        }


Step = Callable[[int, float, bool], bool]


class ControlLoop:
    """`run(step, fileno, wake_by)` waits for the sensor descriptor `fileno()` (None: no
    descriptor, wait out the deadline) or the deadline, then calls `step(cycle, now_s, due)`;
    `due` says the deadline has come. `step` returns whether it ran a cycle: a wake-up on a
    partial frame may run none, and then the deadline stands. The deadline is one period after
    the last cycle (1 + FRAME_GRACE periods after one woken by a frame), or earlier if
    `wake_by()` (loop seconds) says so: the watchdog's expiry.
    """

    def __init__(self, rate_hz: float, duration_s: float | None = None) -> None:
        self.period_s = 1.0 / rate_hz
        self.duration_s = duration_s
        self.stats = LoopStats(self.period_s)
        self.stopping = False
        self.stop_reason = ""
        self.t0 = time.perf_counter()

    def stop(self, reason: str = "stopped") -> None:
        self.stopping = True
        self.stop_reason = self.stop_reason or reason

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.stop(signal.Signals(signum).name)

    def now_s(self) -> float:
        return time.perf_counter() - self.t0

    def _wait(self, fd: int | None, timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        if fd is None:
            time.sleep(timeout_s)
            return
        try:
            select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):  # the descriptor went away under us: wait the deadline out
            time.sleep(min(timeout_s, self.period_s))

    def run(
        self,
        step: Step,
        fileno: Callable[[], int | None] = lambda: None,
        wake_by: Callable[[], float] = lambda: math.inf,
    ) -> LoopStats:
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        s = self.stats
        try:
            with steady_heap():
                # loop time runs on from the loop's creation (what came before, the deployer's
                # tare, read the same clock); the duration counts from here
                next_tick_s = self.now_s()  # the first cycle is due at once
                end_s = math.inf if self.duration_s is None else next_tick_s + self.duration_s
                k = 0
                while not self.stopping:
                    deadline_s = min(next_tick_s, wake_by(), end_s)
                    self._wait(fileno(), deadline_s - self.now_s())
                    start_s = self.now_s()
                    if start_s >= end_s:
                        self.stop("duration reached")
                        break
                    due = start_s >= deadline_s
                    if not step(k, start_s, due):
                        continue
                    s.work_s.append(self.now_s() - start_s)
                    s.cycles += 1
                    if due:
                        s.tick_cycles += 1
                        lateness_s = start_s - deadline_s
                        s.tick_lateness_s.append(lateness_s)
                        s.misses += lateness_s > MISS_FRACTION * self.period_s
                    else:
                        s.frame_cycles += 1
                    next_tick_s = start_s + self.period_s * (1.0 if due else 1.0 + FRAME_GRACE)
                    k += 1
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return s


@contextlib.contextmanager
def steady_heap() -> Iterator[None]:
    """Freeze every object that exists (see the module docstring) for the block, and thaw them
    after it. Freezing costs nothing; garbage that exists is frozen with the rest, so a caller
    with a start-up to spare collects first (`gc.collect()`, tens of ms: not here, where a
    loop's clock may already run)."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def realtime(priority: int) -> Iterator[str]:
    """Run the block under SCHED_FIFO at `priority` (0: unchanged), restoring the policy after;
    yields a one-line note of what was done (a refusal is a note, not an error)."""
    if priority <= 0:
        yield ""
        return
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:  # not permitted, or no such call on this OS
        yield f"realtime_priority={priority}: not applied ({exc}); running at normal priority"
        return
    try:
        yield f"running under SCHED_FIFO priority {priority}"
    finally:
        os.sched_setscheduler(0, policy, param)


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"  # the kernel's PM QoS CPU latency request


@contextlib.contextmanager
def cpu_wakeup_latency(limit_us: int | None, device: str = CPU_LATENCY_DEVICE) -> Iterator[str]:
    """Hold the kernel's request that no CPU idles in a state slower than `limit_us` to wake
    (None: no request) for the block; the request lasts while the descriptor is open. Yields a
    one-line note (a refusal is a note, not an error)."""
    if limit_us is None:
        yield ""
        return
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as exc:
        yield f"cpu_wakeup_latency_us={limit_us}: not applied ({exc}); CPUs idle as the kernel chooses"
        return
    try:
        os.write(fd, struct.pack("=i", limit_us))  # the device takes a native 32-bit integer
        yield f"holding CPU wake-up latency <= {limit_us} us ({device})"
    finally:
        os.close(fd)
