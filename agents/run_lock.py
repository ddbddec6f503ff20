"""One writer per run directory. A training run holds an exclusive `fcntl` lock on RUN_DIR/
.writer.lock for as long as it runs, so a second process on the same machine cannot write
there at the same time (it is refused, or a sweep's retry waits for the lock). A sweep's
attempt also carries a fencing token, its trial number (a retry's is higher): the highest token
that took the directory is kept in RUN_DIR/fence.json, and before every write the writer checks
that the token there is still its own and that its trial is still its own (`still_mine`: the
study still has it running). A worker paused past its heartbeat's grace (SIGSTOP, a frozen VM)
whose trial another worker has taken stops without writing when it wakes (`RunTaken`).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path

from agents.atomic_dir import write_file
from configs.schema import ConfigError

LOCK_NAME = ".writer.lock"
FENCE_NAME = "fence.json"
RUN_LOCK_FILES = (LOCK_NAME, FENCE_NAME)  # a directory holding only these holds no run yet
WAIT_POLL_S = 0.5


class RunTaken(Exception):
    """Another writer has taken this run directory: stop without writing anything more."""


def writer_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class RunLock:
    """The run directory's lock, and the fence when `token` is given. `acquire` (idempotent)
    before the first write, `check` before each write, `release` at the end."""

    def __init__(
        self,
        run_dir: Path,
        token: int | None = None,
        still_mine: Callable[[], bool] | None = None,
        wait: bool = False,
    ) -> None:
        self.run_dir, self.token, self.still_mine, self.wait = Path(run_dir), token, still_mine, wait
        self._fd: int | None = None

    def _holder(self) -> str:
        try:
            return (self.run_dir / LOCK_NAME).read_text(errors="replace")[:80].strip() or "another process"
        except OSError:
            return "another process"

    def fence(self) -> int | None:
        """The highest token that has taken the directory (None: none yet)."""
        try:
            return int(json.loads((self.run_dir / FENCE_NAME).read_text())["token"])
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def acquire(self) -> None:
        if self._fd is not None:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.run_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        try:
            self._lock(fd)
            os.ftruncate(fd, 0)
            os.pwrite(fd, writer_name().encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        if self.token is not None:
            taken = self.fence()
            if taken is not None and taken > self.token:
                self.release()
                raise RunTaken(f"{self.run_dir}: taken by a later attempt (token {taken} > {self.token})")
            write_file(self.run_dir / FENCE_NAME, json.dumps({"token": self.token, "writer": writer_name()}))

    def _lock(self, fd: int) -> None:
        said = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if not self.wait:
                    raise ConfigError(
                        f"{self.run_dir}: being written by {self._holder()}; a run directory has "
                        "one writer at a time (wait for it to end, or stop it)"
                    ) from None
                if not said:
                    print(f"{self.run_dir}: held by {self._holder()}; waiting for it to stop", flush=True)
                    said = True
                time.sleep(WAIT_POLL_S)

    def check(self) -> None:
        """Before a write: raises RunTaken if the trial or the directory is no longer ours."""
        if self.still_mine is not None and not self.still_mine():
            raise RunTaken(f"{self.run_dir}: this attempt's trial was given to another worker")
        if self.token is not None and self.fence() != self.token:
            raise RunTaken(f"{self.run_dir}: taken by another attempt (token {self.fence()})")

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None
