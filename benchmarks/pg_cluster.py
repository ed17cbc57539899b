"""A throwaway PostgreSQL cluster from Debian's ``postgresql`` package (15), for the tests
(tests/server/conftest.py) and the multi-rig benchmark.

``initdb`` on a fresh temporary directory, ``pg_ctl start`` on a free loopback port, one
database per test (``create_database``), and at the end ``pg_ctl stop`` and the directory
removed. initdb refuses to run as root, and CI runs as root: as root the cluster runs as an
unprivileged system user (``postgres``, which the Debian package creates, else
``catheter-pg``, created with ``useradd --system``) through ``runuser``, in a directory that
user owns. The cluster trusts loopback connections and skips fsync: it holds test data only.
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

PG_VERSION = 15
BINDIR_VARIABLE = "CATHETER_PG_BINDIR"
SERVICE_USERS = ("postgres", "catheter-pg")  # the Debian package's user, else our own
SUPERUSER = "catheter"
START_TIMEOUT_S = 60
START_ATTEMPTS = 3  # another process may take the free port before the server binds it
# A test cluster: no durability, enough connections for two consoles and their load.
SERVER_SETTINGS = {
    "listen_addresses": "'127.0.0.1'",
    "fsync": "off",
    "synchronous_commit": "off",
    "full_page_writes": "off",
    "max_connections": "200",
    "shared_buffers": "32MB",
}


class ClusterError(RuntimeError):
    """The throwaway cluster could not be set up or started (the server log's tail says why)."""


def find_bindir() -> Path | None:
    """The folder with initdb and pg_ctl: $CATHETER_PG_BINDIR, Debian's PostgreSQL 15, any
    other Debian version, or the PATH; None when there are none."""
    given = os.environ.get(BINDIR_VARIABLE)
    candidates = [Path(given)] if given else [
        Path(f"/usr/lib/postgresql/{PG_VERSION}/bin"),
        *sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True),
    ]
    on_path = shutil.which("initdb")
    if on_path and not given:
        candidates.append(Path(on_path).parent)
    for folder in candidates:
        if all(os.access(folder / tool, os.X_OK) for tool in ("initdb", "pg_ctl", "postgres")):
            return folder
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def service_user() -> str | None:
    """None when not root (the cluster runs as the current user); else an unprivileged user,
    created when missing."""
    if os.geteuid() != 0:
        return None
    for name in SERVICE_USERS:
        try:
            pwd.getpwnam(name)
            return name
        except KeyError:
            continue
    name = SERVICE_USERS[-1]
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin",
                    name], check=True, capture_output=True)
    return name


class PostgresCluster:
    """One running cluster; use it as a context manager (stopped and removed on exit)."""

    def __init__(self, bindir: Path, user: str | None) -> None:
        self.bindir = bindir
        self.user = user
        self.root = Path(tempfile.mkdtemp(prefix="catheter-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = 0
        self._names = itertools.count(1)
        if user is not None:
            entry = pwd.getpwnam(user)
            os.chown(self.root, entry.pw_uid, entry.pw_gid)

    @classmethod
    def start(cls, bindir: Path | None = None) -> PostgresCluster:
        """initdb and start a cluster; ClusterError (with the log's tail) when it fails."""
        bindir = bindir or find_bindir()
        if bindir is None:
            raise ClusterError("PostgreSQL's initdb and pg_ctl are not installed "
                               "(Debian: apt-get install postgresql)")
        cluster = cls(bindir, service_user())
        atexit.register(cluster.stop)
        try:
            cluster._initdb()
            cluster._start()
        except BaseException:
            cluster.stop()
            raise
        return cluster

    # ----------------------------------------------------------------- lifetime
    def _run(self, *args: str, timeout_s: float = START_TIMEOUT_S) -> None:
        command = [str(self.bindir / args[0]), *args[1:]]
        if self.user is not None:
            command = ["runuser", "-u", self.user, "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s,
                              cwd=self.root)
        if done.returncode != 0:
            raise ClusterError(f"{args[0]} failed ({done.returncode}): "
                               f"{(done.stderr or done.stdout).strip()[-2000:]}{self._log_tail()}")

    def _initdb(self) -> None:
        self._run("initdb", "-D", str(self.data), "-U", SUPERUSER, "--auth=trust",
                  "--encoding=UTF8", "--locale=C", "--no-sync", "--no-instructions")
        settings = {**SERVER_SETTINGS, "unix_socket_directories": f"'{self.root}'"}
        with (self.data / "postgresql.conf").open("a") as conf:  # keeps its owner
            conf.writelines(f"{key} = {value}\n" for key, value in settings.items())

    def _start(self) -> None:
        for attempt in range(START_ATTEMPTS):
            self.port = free_port()
            try:
                self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-w",
                          "-t", str(START_TIMEOUT_S), "-o", f"-p {self.port}", "start",
                          timeout_s=START_TIMEOUT_S + 10)
                return
            except ClusterError:
                if attempt == START_ATTEMPTS - 1:
                    raise

    def stop(self) -> None:
        """Stop the server (immediately: the data is thrown away) and remove the directory."""
        if not self.root.exists():
            return
        # A server that does not stop is removed below all the same (it has lost its files).
        if (self.data / "postmaster.pid").exists():
            with contextlib.suppress(ClusterError, subprocess.TimeoutExpired):
                self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> PostgresCluster:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def _log_tail(self) -> str:
        try:
            return "\nserver log:\n" + self.log.read_text()[-2000:]
        except OSError:
            return ""

    # ----------------------------------------------------------------- databases
    def url(self, database: str = "postgres") -> str:
        """The SQLAlchemy URL of `database` (the console's CATHETER_DATABASE_URL)."""
        return f"postgresql+psycopg://{SUPERUSER}@127.0.0.1:{self.port}/{database}"

    def _admin(self, sql: str) -> None:
        import psycopg

        with psycopg.connect(host="127.0.0.1", port=self.port, user=SUPERUSER,
                             dbname="postgres", autocommit=True) as connection:
            connection.execute(sql)

    def create_database(self, prefix: str = "test") -> str:
        """A new empty database; its URL."""
        name = f"{prefix}_{next(self._names)}"
        self._admin(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def drop_database(self, url: str) -> None:
        """Drop the database of `url`, closing what is still connected to it."""
        name = url.rsplit("/", 1)[1]
        self._admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
