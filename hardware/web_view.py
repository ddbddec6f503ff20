"""`--view web`: a live page on 127.0.0.1 for `ankle deploy` and `ankle emulate`.

The page (web_view.html) draws each module's plantar force on a picture of the foot and over
time, the stance label, the valve angle with the servo angle beside it, and loop health (rate,
missed ticks, drops, watchdog). It is fed by server-sent events from a stdlib HTTP server on
its own threads.

The control loop never waits on the view: `publish()` only replaces the latest snapshot (one
reference assignment, no lock, no queue to fill). The event stream sends the newest snapshot
at `view.update_hz`; snapshots replaced before any client saw them are counted as `skipped`.

Binding to a loopback address keeps other machines out, but not a page in the user's own
browser: DNS rebinding points a hostile name at 127.0.0.1, and that page could then read
`/state`. So every request must name, in its Host header, an address the view listens on (the
bound address or the configured name, with the bound port); any other is refused (403) and
counted (`refused_hosts`).
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from typing import Protocol

from hardware.hardware_config import ViewConfig

PAGE = "web_view.html"


def no_minus_zero(value: float, digits: int = 0) -> float:
    """The value as it will print with `digits` decimals, without a "-0" (an estimate of -0.3 N
    reads 0 N, not -0 N)."""
    return round(value, digits) + 0.0


@dataclass(frozen=True)
class ViewSnapshot:
    """What the live views show at one moment (the terminal line and the page).

    Angles: `servo_deg` is what the servo board is sent (-60..60), `valve_deg` the damper
    valve's adjustment it gives (0..270). Forces NaN: no frame yet.
    """

    source: str  # "deploy" (estimated forces) or "emulate" (the emulator's true forces)
    t_s: float
    force_rear_N: float
    force_fore_N: float
    stance: str
    servo_deg: float
    valve_deg: float
    in_safe: bool  # deploy: the safety guard holds the safe setting; emulate: command timeout
    rate_hz: float
    misses: int
    drops: int
    backlog: int
    watchdog_trips: int

    def line(self) -> str:
        """The terminal's live line."""
        state = "SAFE" if self.in_safe else "ctrl"
        forces = (
            f"rear {no_minus_zero(self.force_rear_N):6.0f} N  "
            f"fore {no_minus_zero(self.force_fore_N):6.0f} N  {self.stance:12s}"
            if math.isfinite(self.force_rear_N)
            else f"{'waiting for sensor frames':40s}"
        )
        return (
            f"\r{forces} valve {self.valve_deg:5.1f} deg (servo {self.servo_deg:+5.1f} deg)  {state}  "
            f"loop {self.rate_hz:6.1f} Hz  missed {self.misses}  drops {self.drops} "
            f"(+{self.backlog} backlog at start)   "
        )

    def to_json(self, **extra: int) -> str:
        """JSON for the page (NaN becomes null), with `extra` fields added."""
        values = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()
        }
        return json.dumps(values | extra)


class RateMeter:
    """Events per second over the last `window_s` (for the views' rate: smooth enough to read,
    recent enough to show a stall)."""

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self.since_s, self.count, self.rate_hz = 0.0, 0, 0.0

    def update(self, count: int, now_s: float) -> float:
        if now_s - self.since_s >= self.window_s:
            self.rate_hz = (count - self.count) / (now_s - self.since_s)
            self.since_s, self.count = now_s, count
        return self.rate_hz


class SnapshotSink(Protocol):
    """A live view: takes a snapshot and returns at once (the loop never waits on it)."""

    def publish(self, snapshot: ViewSnapshot) -> None: ...


class LiveViews:
    """A running loop's live views, the browser view's sink and the terminal line: fed at most
    `update_hz` times a second from any cycle (so a stall shows at once), never waiting;
    `rate` turns the loop's own count (cycles, frames) into a rate for them."""

    def __init__(self, sink: SnapshotSink | None, terminal: bool, update_hz: float) -> None:
        self.sink, self.terminal = sink, terminal
        self.every_s = 1.0 / update_hz
        self.next_s = -math.inf
        self.rate = RateMeter()
        self.latest: ViewSnapshot | None = None

    def due(self, now_s: float) -> bool:
        """Whether a snapshot is wanted at loop time now_s (then the next one a period on)."""
        if (self.sink is None and not self.terminal) or now_s < self.next_s:
            return False
        self.next_s = now_s + self.every_s
        return True

    def show(self, snapshot: ViewSnapshot) -> None:
        self.latest = snapshot
        if self.sink is not None:
            self.sink.publish(snapshot)
        if self.terminal:
            sys.stderr.write(snapshot.line())
            sys.stderr.flush()

    def end(self) -> None:
        """The terminal line's end (after the loop)."""
        if self.terminal:
            sys.stderr.write("\n")


class _IPv6Server(ThreadingHTTPServer):
    """The server on an IPv6 address (`view.host: "::1"`)."""

    address_family = socket.AF_INET6


class WebView:
    """The server and the latest-value handoff (see module docstring)."""

    def __init__(self, cfg: ViewConfig) -> None:
        self.cfg = cfg
        self._latest: tuple[int, ViewSnapshot] | None = None
        self.published = 0
        self.sent = 0  # snapshots sent to at least one client
        self._last_sent_seq = 0
        self.refused_hosts = 0  # requests whose Host header named another address (DNS rebinding)
        self.stopping = threading.Event()
        page = files("hardware").joinpath(PAGE).read_text(encoding="utf-8")
        filled = {"__HISTORY_S__": repr(cfg.history_s), "__UPDATE_HZ__": f"{cfg.update_hz:g}"}
        for placeholder, value in filled.items():
            page = page.replace(placeholder, value)
        self.page = page.encode()
        view = self

        class Handler(BaseHTTPRequestHandler):
            """/ the page, /state the newest snapshot (JSON), /events the live stream."""

            def do_GET(self) -> None:  # noqa: N802 - the stdlib's name
                path = self.path.split("?")[0]
                if not view.host_allowed(self.headers.get("Host")):
                    view.refused_hosts += 1
                    self._reply(403, "text/plain", b"refused: the Host header names another address")
                elif path == "/":
                    self._reply(200, "text/html; charset=utf-8", view.page)
                elif path == "/state":
                    latest = view._latest
                    body = latest[1].to_json().encode() if latest else b"null"
                    self._reply(200, "application/json", body)
                elif path == "/events":
                    view._stream(self)
                elif path == "/favicon.ico":  # the page declares none; a browser asks anyway
                    self._reply(204, "image/x-icon", b"")
                else:
                    self._reply(404, "text/plain", b"not found")

            def _reply(self, code: int, kind: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - the stdlib's name
                pass  # the terminal belongs to the live line

        server_class = _IPv6Server if ":" in cfg.host else ThreadingHTTPServer
        self.server = server_class((cfg.host, cfg.port), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, name="web-view", daemon=True)
        try:
            self.thread.start()
        except BaseException:  # the socket is this constructor's to close
            self.server.server_close()
            raise

    def allowed_hosts(self) -> set[str]:
        """The Host header values a request may carry: the bound address and the configured
        name (`localhost`), each with the bound port (IPv6 in brackets, as RFC 3986 writes it)."""
        address, port = self.server.server_address[:2]
        names = {address, self.cfg.host}
        return {f"[{n}]:{port}" if ":" in n else f"{n}:{port}" for n in names}

    def host_allowed(self, host: str | None) -> bool:
        """Whether a request's Host header names this view (a missing header is refused)."""
        return host is not None and host.strip().lower() in self.allowed_hosts()

    @property
    def url(self) -> str:
        host, port = self.server.server_address[:2]
        return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"

    @property
    def skipped(self) -> int:
        """Snapshots replaced before any client was sent them (the view's drops)."""
        return max(self._last_sent_seq - self.sent, 0)

    def publish(self, snapshot: ViewSnapshot) -> None:
        """Hand over the newest snapshot; returns at once."""
        self.published += 1
        self._latest = (self.published, snapshot)

    def _stream(self, handler: BaseHTTPRequestHandler) -> None:
        handler.send_response(200)
        handler.send_header("Content-Type", "text/event-stream")
        handler.send_header("Cache-Control", "no-store")
        handler.end_headers()
        seen = 0
        period_s = 1.0 / self.cfg.update_hz
        with contextlib.suppress(OSError):  # the page went away
            while not self.stopping.is_set():
                latest = self._latest
                if latest is not None and latest[0] != seen:
                    seen, snapshot = latest
                    if seen > self._last_sent_seq:
                        self._last_sent_seq = seen
                        self.sent += 1
                    handler.wfile.write(f"data: {snapshot.to_json(view_skipped=self.skipped)}\n\n".encode())
                    handler.wfile.flush()
                time.sleep(period_s)

    def __enter__(self) -> WebView:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.stopping.set()
        self.server.shutdown()
        self.server.server_close()


@contextlib.contextmanager
def web_view(cfg: ViewConfig, wanted: str | None, port: int | None = None) -> Iterator[WebView | None]:
    """The browser view if `--view web` (on `port` if given), closed afterwards; prints where."""
    if wanted != "web":
        yield None
        return
    cfg = cfg if port is None else cfg.model_copy(update={"port": port})
    try:
        view = WebView(cfg)
    except OSError as exc:
        raise OSError(
            f"--view web: cannot listen on {cfg.host}:{cfg.port} ({exc.strerror or exc}); "
            "--view-port 0 picks a free port"
        ) from None
    with view:
        print(f"live view on {view.url}", file=sys.stderr, flush=True)
        yield view
