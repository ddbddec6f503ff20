"""Ctrl-C and SIGTERM during training (a cluster scheduler sends SIGTERM, then SIGKILL after
a grace period): the first asks the run to stop at the next rollout boundary, where a
checkpoint is exact (agents/callbacks.CheckpointCallback); a second one stops at once, and
the run then resumes from its last checkpoint. Outside `deferred()` either signal stops at
once, as Ctrl-C does in any Python program."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Training stopped by a signal; `signum` gives the exit status 128 + signum."""

    def __init__(self, signum: int, message: str = "") -> None:
        super().__init__(message)
        self.signum = signum


class StopRequest:
    """The signal handlers of one training run and the stop they ask for."""

    def __init__(self) -> None:
        self.signum: int | None = None  # the first signal received while deferring
        self._deferring = False

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if not self._deferring or self.signum is not None:
            raise Interrupted(signum)
        self.signum = signum
        name = signal.Signals(signum).name
        print(
            f"\n{name}: stopping at the end of this rollout to save a checkpoint "
            "(again to stop at once, losing the steps since the last checkpoint)",
            flush=True,
        )

    @contextmanager
    def installed(self) -> Iterator[StopRequest]:
        """SIGINT and SIGTERM handled by this request (in the main thread; elsewhere Python
        delivers no signals, and the handlers are left as they are)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {s: signal.signal(s, self._on_signal) for s in STOP_SIGNALS}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Within: the first signal only sets `signum`."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False


@contextmanager
def sigterm_as_ctrl_c() -> Iterator[None]:
    """Within (the main thread): SIGTERM raises `Interrupted`, a KeyboardInterrupt, so that a
    command stopped by `timeout` or a scheduler takes the path of Ctrl-C (its files written)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signum)

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
