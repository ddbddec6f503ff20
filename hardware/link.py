"""A serial link by pyserial URL (a device path, `loop://`, `socket://host:port`, a pseudo-
terminal) with timeouts everywhere and reconnection after the device goes away.

The control loop must never wait on a port: reads take only what has arrived, and closing a
lost port or opening it again happens on a helper thread (pyserial's socket `close()` alone
sleeps 300 ms). While a port is away the link reads nothing and refuses writes (counted).

A device or pseudo-terminal (pyserial's POSIX `Serial`, whose descriptor it opens
non-blocking and raw) is read and written with one system call each on the frame-to-command
path: pyserial's own `in_waiting` + `read` take an ioctl, a select and a read, and its
`write` a write and a select. pyserial remains the fallback for the rest of a partial write
(within the write timeout) and for the URL transports.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import queue
import threading
import time
from collections.abc import Callable
from urllib.parse import urlsplit

import serial

from hardware.hardware_config import LinkConfig

_PORT_ERRORS = (serial.SerialException, OSError, ValueError, TypeError)


class LinkError(OSError):
    """A port that could not be opened within the connect timeout (named, with the error)."""


def is_board_device(url: str) -> bool:
    """True for a serial device of real hardware (/dev/ttyACM0, /dev/ttyUSB0, a udev symlink
    to one); False for URLs and pseudo-terminals (the emulator's links resolve to /dev/pts/N)."""
    if "://" in url:
        return False
    real = os.path.realpath(url)
    return real.startswith("/dev/") and not real.startswith(("/dev/pts/", "/dev/ptmx"))


def check_url(url: str, role: str = "port") -> None:
    """Refuse a malformed pyserial URL at once (a ValueError naming it), so that a typo is a
    usage error rather than a port that never comes. A plain path is a device (checked when
    opened: a board may be plugged in later)."""
    if "://" not in url:
        if not url:
            raise ValueError(f"{role}: empty; give a device path or a URL such as socket://HOST:PORT")
        return
    parts = urlsplit(url)
    scheme = parts.scheme
    if not scheme or importlib.util.find_spec(f"serial.urlhandler.protocol_{scheme}") is None:
        raise ValueError(
            f"{role} {url!r}: unknown URL scheme {scheme!r}; use a device path, socket://HOST:PORT, "
            "rfc2217://HOST:PORT or loop://"
        )
    if scheme in ("socket", "rfc2217"):
        try:
            port = parts.port
        except ValueError:
            port = None
        if not parts.hostname or port is None or not 0 < port < 65536:
            raise ValueError(f"{role} {url!r}: expected {scheme}://HOST:PORT with PORT in 1..65535")


class _Worker:
    """One daemon thread that runs the link's slow jobs (closing, reopening) in order."""

    def __init__(self, name: str) -> None:
        self.jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while (job := self.jobs.get()) is not None:
            with contextlib.suppress(Exception):  # a failing close or open must not end the worker
                job()

    def submit(self, job: Callable[[], None]) -> None:
        self.jobs.put(job)

    def finish(self, timeout_s: float) -> None:
        self.jobs.put(None)
        self.thread.join(timeout_s)


def direct_fd(port: serial.SerialBase) -> int | None:
    """The non-blocking descriptor of a device or pseudo-terminal opened by pyserial's POSIX
    `Serial`, for single-call reads and writes; None for anything else (URL transports, a
    port whose descriptor is blocking or closed)."""
    if type(port) is not serial.Serial:  # not the VTIME variant, not a URL handler
        return None
    fd = getattr(port, "fd", None)
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        return None if os.get_blocking(fd) else fd
    except OSError:
        return None


def _close_quietly(port: serial.SerialBase) -> None:
    with contextlib.suppress(*_PORT_ERRORS):
        port.close()


class SerialLink:
    """One board's port: non-blocking reads and writes for the control loop, with the port's
    loss, closing and reopening handled off the loop thread and counted (`disconnects`,
    `write_failures`, `opens`). `connect()` waits for the first open (bounded)."""

    def __init__(self, url: str, baud: int, cfg: LinkConfig, role: str = "port") -> None:
        check_url(url, role)
        self.url, self.baud, self.cfg, self.role = url, baud, cfg, role
        self.is_socket = url.startswith("socket://")
        self.port: serial.SerialBase | None = None
        self.disconnects = 0
        self.write_failures = 0
        self.opens = 0  # successful opens; a reader compares it to notice a fresh connection
        self.last_error = ""
        self._direct: tuple[serial.SerialBase, int] | None = None  # a port and its direct_fd
        self._reopening = False
        self._next_attempt = 0.0
        self._lock = threading.Lock()
        self._worker = _Worker(f"link-{role}")

    # ---- opening -------------------------------------------------------------------------

    def _open_port(self) -> serial.SerialBase:
        return serial.serial_for_url(
            self.url,
            baudrate=self.baud,
            timeout=0.0 if self.is_socket else self.cfg.read_timeout_s,
            write_timeout=self.cfg.write_timeout_s,
        )

    def try_open(self) -> bool:
        """One attempt, on the caller's thread; False (error kept in `last_error`) if it fails."""
        try:
            port = self._open_port()
        except _PORT_ERRORS as exc:
            self.last_error = str(exc) or type(exc).__name__
            return False
        with self._lock:
            self.port = port
            fd = direct_fd(port)  # checked once here: the loop's reads and writes add no call
            self._direct = (port, fd) if fd is not None else None
            self.opens += 1
        return True

    def connect(self, timeout_s: float | None = None) -> None:
        """Open the port, retrying every `reconnect_interval_s` for up to `timeout_s`
        (`link.connect_timeout_s`); a LinkError names the port and the last error."""
        timeout_s = self.cfg.connect_timeout_s if timeout_s is None else timeout_s
        give_up = time.monotonic() + timeout_s
        while not self.try_open():
            if time.monotonic() + self.cfg.reconnect_interval_s > give_up:
                raise LinkError(
                    f"{self.role} {self.url}: cannot open ({self.last_error}); gave up after {timeout_s:g} s"
                )
            time.sleep(self.cfg.reconnect_interval_s)

    def _reopen_in_background(self) -> None:
        def attempt() -> None:
            try:
                if self.port is None:
                    self.try_open()
            finally:
                self._next_attempt = time.monotonic() + self.cfg.reconnect_interval_s
                self._reopening = False

        self._reopening = True
        self._worker.submit(attempt)

    def _ensure(self) -> bool:
        if self.port is None and not self._reopening and time.monotonic() >= self._next_attempt:
            self._reopen_in_background()
        return self.port is not None

    def _fd(self, port: serial.SerialBase) -> int | None:
        direct = self._direct
        return direct[1] if direct is not None and direct[0] is port else None

    def _lost(self, port: serial.SerialBase) -> None:
        with self._lock:
            if self.port is not port:  # already handled
                return
            self.port = None
        self.disconnects += 1
        self._next_attempt = time.monotonic() + self.cfg.reconnect_interval_s
        self._worker.submit(lambda: _close_quietly(port))

    # ---- the loop's side -----------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self.port is not None

    def fileno(self) -> int | None:
        """The descriptor that turns readable when bytes arrive (None: the port is away or has
        none, as `loop://`), for the control loop's wait."""
        port = self.port
        if port is None:
            return None
        sock = getattr(port, "_socket", None)
        if sock is not None:
            return sock.fileno()
        fd = getattr(port, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def read_available(self, limit: int = 65536) -> bytes:
        """Whatever has arrived (possibly nothing); never waits, never raises."""
        if not self._ensure():
            return b""
        port = self.port
        if port is None:
            return b""
        fd = self._fd(port)
        try:
            if fd is not None:
                with contextlib.suppress(BlockingIOError):
                    data = os.read(fd, limit)
                    if data:
                        return data
                # nothing (pyserial's VMIN 0 reads return b"" rather than EAGAIN): pyserial's
                # ioctl below tells an empty port from one that went away
            waiting = port.in_waiting
            if not waiting:
                return b""
            # socket:// reports only that something is there (1): take all that has come (its
            # read timeout is 0, so this never waits); other ports report the exact count
            return port.read(limit if self.is_socket else min(waiting, limit))
        except _PORT_ERRORS:
            self._lost(port)
            return b""

    def write(self, data: bytes) -> bool:
        """Send; False if the port is away or the write timed out (both counted)."""
        port = self.port if self._ensure() else None
        if port is None:
            self.write_failures += 1
            return False
        try:
            fd = self._fd(port)
            if fd is not None:
                try:
                    written = os.write(fd, data)
                except BlockingIOError:
                    written = 0
                if written == len(data):
                    return True
                data = data[written:]  # the rest through pyserial, within its write timeout
            port.write(data)
            return True
        except serial.SerialTimeoutException:
            self.write_failures += 1
            return False
        except _PORT_ERRORS:
            self.write_failures += 1
            self._lost(port)
            return False

    def __enter__(self) -> SerialLink:
        """Connect (a LinkError after `connect_timeout_s`); the link is closed if that fails."""
        try:
            self.connect()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self, timeout_s: float = 2.0) -> None:
        """Close for good (at the end of a run, not inside the loop): waits for the helper
        thread's pending jobs, then closes the port."""
        self._worker.finish(timeout_s)
        with self._lock:
            port, self.port = self.port, None
        if port is not None:
            _close_quietly(port)
