"""Where a sweep's study lives: a storage URL opened as an Optuna storage whose running trials
send heartbeats, so that a trial whose worker died is failed and queued again.

    postgresql://USER@HOST[:PORT]/DB   many machines (Optuna's RDB storage)
    sqlite:///PATH.db                   one machine
    journal:PATH                        one machine, a journal file (no server)

A PostgreSQL password is read as PostgreSQL's own tools read it: from PGPASSWORD or from a
~/.pgpass (PGPASSFILE) line `HOST:PORT:DB:USER:PASSWORD` (libpq does this). A password written
into the URL (`USER:PASSWORD@` or `?password=`) still works but is taken out of it at once:
every message shows the URL with *** in its place, and workers started here get it through
PGPASSWORD, never on their command line (which any user of the machine can read).

Optuna's RDB storage has heartbeats; its journal storage has none, so `JournalHeartbeatStorage`
adds them the same way (a timestamp attribute on the trial, judged against the grace period).
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import optuna
from optuna.storages import BaseStorage, JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages._heartbeat import BaseHeartbeat  # the interface fail_stale_trials uses
from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock
from optuna.trial import FrozenTrial, TrialState

from ankle.sweep_config import HeartbeatConfig
from configs.schema import ConfigError

HEARTBEAT_ATTR = "sweep:heartbeat_unix_s"
FORMS = "postgresql://USER@HOST:PORT/DB, sqlite:///PATH.db or journal:PATH"
CREATE_ATTEMPTS = 5
StaleCallback = Callable[[optuna.Study, FrozenTrial], None]


class JournalHeartbeatStorage(JournalStorage, BaseHeartbeat):
    """A journal-file storage with heartbeats: a running trial's worker writes the time to a
    trial attribute; a running trial whose last beat (or start) is older than the grace period
    is stale. All workers share one machine's clock, as they share its file."""

    def __init__(self, path: Path) -> None:
        super().__init__(JournalFileBackend(str(path), lock_obj=JournalFileOpenLock(str(path))))
        self.heartbeat_interval: int | None = None
        self.grace_period: int | None = None
        self.heartbeat_stale_trial_callback: StaleCallback | None = None

    def record_heartbeat(self, trial_id: int) -> None:
        self.set_trial_system_attr(trial_id, HEARTBEAT_ATTR, time.time())

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        assert self.heartbeat_interval is not None
        grace = self.grace_period or 2 * self.heartbeat_interval
        now = time.time()
        stale = []
        for trial in self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,)):
            # A retry inherits its dead predecessor's attributes: a beat counts from the start.
            started = trial.datetime_start.timestamp() if trial.datetime_start else now
            if now - max(trial.system_attrs.get(HEARTBEAT_ATTR, started), started) > grace:
                stale.append(trial._trial_id)
        return stale

    def get_heartbeat_interval(self) -> int | None:
        return self.heartbeat_interval

    def get_heartbeat_stale_trial_callback(self) -> StaleCallback | None:
        return self.heartbeat_stale_trial_callback


def _rdb_url(url: str) -> str:
    """postgresql:// through psycopg (3) unless psycopg2 is what is installed."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            try:
                import psycopg  # noqa: F401

                return "postgresql+psycopg://" + url[len(prefix) :]
            except ImportError:
                return "postgresql://" + url[len(prefix) :]
    return url


_QUERY_PASSWORD = re.compile(r"([?&]password=)([^&#]*)", re.IGNORECASE)
# USER:PASSWORD@ split as SQLAlchemy splits it (the user holds no ':' or '/', the password
# runs to the first '@'), so an '@' later in the URL (in its query) is not taken for it
_USER_PASSWORD = re.compile(r"^([\w+.-]+://[^:/]*):([^@]*)@")


def split_password(url: str) -> tuple[str, str | None]:
    """The URL without its password (`USER:PASSWORD@` or `?password=`), and the password
    (percent-decoded), or None when it has none."""
    password = None
    found = _USER_PASSWORD.match(url)
    if found:
        password, url = unquote(found.group(2)), f"{found.group(1)}@{url[found.end() :]}"
    found = _QUERY_PASSWORD.search(url)
    if found:
        password = unquote(found.group(2))
        url = _QUERY_PASSWORD.sub(lambda m: m.group(1)[0], url).replace("?&", "?").rstrip("?&")
    return url, password


def redacted(url: str) -> str:
    """The URL with *** in place of its password, for anything printed."""
    url = _USER_PASSWORD.sub(r"\1:***@", url, count=1)
    return _QUERY_PASSWORD.sub(lambda m: m.group(1) + "***", url)


def worker_environment(url: str) -> tuple[str, dict[str, str]]:
    """The URL a worker started here is given and its environment: a password travels in
    PGPASSWORD, never on the command line."""
    bare, password = split_password(url)
    env = dict(os.environ)
    if password is not None:
        env["PGPASSWORD"] = password
    return bare, env


def journal_path(url: str) -> Path | None:
    if not url.startswith("journal:"):
        return None
    rest = url[len("journal:") :]
    return Path(rest[2:] if rest.startswith("//") else rest)


def open_storage(url: str, existing: bool = False) -> BaseStorage:
    """The storage behind a URL (heartbeats off until `enable_heartbeat`); a URL of no known
    form, a server that does not answer or a path that cannot be written is one ConfigError.
    `existing` (a report reads, it never creates): a file storage must be there already."""
    shown = redacted(url)
    journal = journal_path(url)
    sqlite = Path(url[len("sqlite:///") :]) if url.startswith("sqlite:///") else None
    file_db = journal or sqlite
    if file_db is not None and (file_db == Path(".") or file_db.name == ":memory:"):  # sqlite's in-memory
        raise ConfigError(
            f"--storage {shown}: names no file (the study would end with its process); use {FORMS}"
        )
    if existing and file_db is not None and not file_db.is_file():
        raise ConfigError(f"--storage {shown}: no such file {file_db} (a report reads a sweep's storage)")
    if journal is not None:
        if not journal.parent.is_dir():
            raise ConfigError(f"--storage {shown}: the journal's directory {journal.parent} does not exist")
        try:
            return JournalHeartbeatStorage(journal)
        except OSError as exc:
            raise ConfigError(f"--storage {shown}: cannot open the journal file: {exc}") from None
    if sqlite is not None:
        if not sqlite.parent.is_dir():
            raise ConfigError(f"--storage {shown}: the database's directory {sqlite.parent} does not exist")
        kwargs: dict[str, Any] = {"connect_args": {"timeout": 60}}
    elif url.startswith(("postgresql://", "postgres://", "postgresql+")):
        url, password = split_password(url)  # no error of SQLAlchemy's or libpq's can print it
        connect = {"connect_timeout": 10} | ({"password": password} if password is not None else {})
        kwargs = {"connect_args": connect, "pool_pre_ping": True}
    else:
        raise ConfigError(f"--storage {shown}: not a storage URL; use {FORMS}")
    import sqlalchemy.exc

    for attempt in range(CREATE_ATTEMPTS):
        try:
            return RDBStorage(_rdb_url(url), engine_kwargs=kwargs)
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError) as exc:
            # Workers starting together on a fresh database all create Optuna's tables; the
            # losers of that race see duplicates and find the tables made on the next try.
            if attempt == CREATE_ATTEMPTS - 1:
                raise ConfigError(f"--storage {shown}: cannot open: {_reason(exc)}") from None
            time.sleep(0.5 * (attempt + 1))
        except (sqlalchemy.exc.SQLAlchemyError, ImportError, ValueError) as exc:
            raise ConfigError(f"--storage {shown}: cannot open: {_reason(exc)}") from None
    raise AssertionError("unreachable")


def _reason(exc: Exception) -> str:
    return str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]


def enable_heartbeat(storage: BaseStorage, hb: HeartbeatConfig) -> None:
    """Turn on the study's heartbeat: stale trials fail and are queued again (with their
    reported evaluations) at most `max_retry` times."""
    if not isinstance(storage, RDBStorage | JournalHeartbeatStorage):
        raise TypeError(f"no heartbeat for {type(storage).__name__}")
    storage.heartbeat_interval = hb.interval_s
    storage.grace_period = hb.grace_s
    storage.heartbeat_stale_trial_callback = RetryHeartbeatStaleTrialCallback(
        max_retry=hb.max_retry, inherit_intermediate_values=True
    )


def study_names(storage: BaseStorage) -> list[str]:
    return sorted(s.study_name for s in storage.get_all_studies())


def load_study(storage: BaseStorage, name: str, url: str) -> optuna.Study:
    """An existing study; an unknown name is one ConfigError naming the studies there."""
    try:
        return optuna.load_study(study_name=name, storage=storage)
    except KeyError:
        names = ", ".join(study_names(storage)) or "none"
        raise ConfigError(
            f"--study {name}: no such study in {redacted(url)} (studies there: {names})"
        ) from None
