"""A throwaway PostgreSQL server for tests: `initdb` and `pg_ctl` from Debian's `postgresql`
package in a fresh temporary directory, listening on 127.0.0.1 at a free port, trust auth (or
a password, if one is given).

initdb refuses to run as root, so under root (CI) the server runs as the `postgres` user (or
`nobody`) that owns the directory. The directory comes from tempfile, not pytest's tmp_path,
because pytest's base directory is readable by root alone; it is removed on stop.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

USER = "sweep"


def postgres_bindir() -> Path | None:
    """The newest installed server's binaries (/usr/lib/postgresql/N/bin), if any."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """Start with `with PostgresServer() as pg:`; `pg.url` is the database URL."""

    def __init__(self, password: str | None = None) -> None:
        """`password`: the user needs it (scram-sha-256), else trust authentication."""
        self.password = password
        bindir = postgres_bindir()
        if bindir is None:
            raise FileNotFoundError("PostgreSQL's initdb is not installed (Debian package postgresql)")
        self.bindir = bindir
        self.dir = Path(tempfile.mkdtemp(prefix="ankle-pg-"))
        self.port = free_port()
        self.run_as: dict[str, int] = {}
        if os.geteuid() == 0:
            name = "postgres" if _user_exists("postgres") else "nobody"
            entry = pwd.getpwnam(name)
            os.chown(self.dir, entry.pw_uid, entry.pw_gid)
            self.run_as = {"user": entry.pw_uid, "group": entry.pw_gid, "extra_groups": []}
        self.url = f"postgresql://{USER}@127.0.0.1:{self.port}/postgres"

    def _run(self, *cmd: str) -> None:
        proc = subprocess.run(
            [str(self.bindir / cmd[0]), *cmd[1:]], cwd=self.dir, capture_output=True, text=True, **self.run_as
        )
        if proc.returncode != 0:
            log = (self.dir / "server.log").read_text() if (self.dir / "server.log").exists() else ""
            raise RuntimeError(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr.strip()} {log[-2000:]}")

    def start(self) -> PostgresServer:
        data = self.dir / "data"
        auth = ["--auth=trust"]
        if self.password is not None:
            pwfile = self.dir / "pwfile"
            pwfile.write_text(self.password + "\n")
            if self.run_as:
                os.chown(pwfile, self.run_as["user"], self.run_as["group"])
            auth = ["--auth=scram-sha-256", f"--pwfile={pwfile}"]
        self._run("initdb", "-D", str(data), "-U", USER, *auth, "-E", "UTF8", "--no-sync")
        options = f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c fsync=off"
        self._run("pg_ctl", "-D", str(data), "-o", options, "-l", str(self.dir / "server.log"), "-w", "start")
        return self

    def stop(self) -> None:
        if (self.dir / "data" / "postmaster.pid").exists():
            self._run("pg_ctl", "-D", str(self.dir / "data"), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> PostgresServer:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _user_exists(name: str) -> bool:
    try:
        pwd.getpwnam(name)
        return True
    except KeyError:
        return False
