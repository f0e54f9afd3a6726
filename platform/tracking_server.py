"""``mp3rl server``: an MLflow tracking server backed by PostgreSQL, for sweeps on a Ray cluster.

SQLite is MLflow's default store and fine for one machine, but a cluster's trials write from many processes on many
nodes; MLflow's guidance is a tracking server in front of a database. This module gives:

* :class:`LocalPostgres` - a PostgreSQL cluster of its own in a folder (``initdb`` + ``pg_ctl`` of Debian's
  ``postgresql`` package), listening on 127.0.0.1 only, trust authentication for one database user. Started as
  root it runs the server as the ``postgres`` system user (PostgreSQL refuses to run as root) and hands the folder
  to that user. For tests (a temp folder, stopped at the end) and for users on one machine (a kept folder: the
  runs survive a restart). A cluster with its own database server passes ``--backend-store-uri`` instead.
* :class:`TrackingServer` - ``mlflow server --backend-store-uri postgresql://... --serve-artifacts
  --artifacts-destination DIR --workers N`` in its own process group: clients on any node upload and download
  artifacts through the server (``mlflow-artifacts:/``), so the artifact folder needs to exist only where the server
  runs. ``mlflow server`` leaves its workers behind on SIGTERM, so :meth:`TrackingServer.stop` signals the whole
  group.
* :class:`ServerSizing` - how many workers (:func:`default_workers`: one per CPU core, fewer where memory is short)
  and the database connection pool of each, sized so that no request waits for a connection (see
  :data:`THREADS_PER_WORKER`); without it MLflow's pool (SQLAlchemy's 5 + 10 overflow) runs dry under a few dozen
  concurrent trials and answers ``400 QueuePool limit ... reached`` after 30 s.
* :class:`ServerAuth` - MLflow's basic authentication (``mlflow server --app-name basic-auth``): users and
  permissions in the server's own SQLite file (``basic_auth.db`` in the auth folder), an admin user created at the
  first start with a password read from a file or from ``MLFLOW_AUTH_ADMIN_PASSWORD``; the password reaches the
  server through its environment only, never its command line, a file of ours or a log line.
* :func:`serve` - what ``mp3rl server`` runs: both of the above until Ctrl-C / SIGTERM, then both stopped.
* :func:`credentials_problem` - the check that sweeps and ``mp3rl report`` run before any compute: one line naming
  the variable when the server wants credentials that ``MLFLOW_TRACKING_USERNAME`` / ``MLFLOW_TRACKING_PASSWORD``
  (MLflow's own client variables) do not give.

Sweeps use the server through ``tracking_uri: http://HOST:PORT`` (or ``MLFLOW_TRACKING_URI``); ``mp3rl report
--tracking-uri http://HOST:PORT`` reads from it.
"""

from __future__ import annotations

import base64
import contextlib
import glob
import os
import pwd
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from mp3rl.platform.ui import stop_group

DB_USER = "mp3rl"
DB_NAME = "mlflow"


class ServerError(RuntimeError):
    """The database or the tracking server could not be started; the message says what to do."""


#: Requests one worker of ``mlflow server`` runs at once: MLflow serves its Flask app from uvicorn through a WSGI
#: middleware that runs every request in anyio's worker threads, 40 at most by default (``anyio.to_thread``'s default
#: capacity limiter). Each request holds one database connection while it runs.
THREADS_PER_WORKER = 40
#: Connections a worker may open beyond its pool (SQLAlchemy's ``max_overflow``): headroom for the rare request
#: that holds a second one; MLflow passes the variable on only when it is non-zero.
POOL_OVERFLOW = 10
#: Memory budgeted per server worker: a uvicorn worker of MLflow's app (its imports, SQLAlchemy engine, request
#: buffers) holds ~0.3 GiB resident once it has served requests (``mlflow server``'s own process another ~0.3 GiB);
#: twice that leaves room for large requests and for the database's connections.
WORKER_MEMORY_BYTES = 640 * 2**20
#: Seconds uvicorn's supervisor waits for a worker's answer to its health check before it kills the worker (see
#: :func:`server_command`): long enough for a worker starved of CPU, short enough to replace one that hangs.
WORKER_HEALTHCHECK_S = 120
#: Workers :func:`default_workers` never exceeds: past this, add servers instead (docs/cluster.md).
MAX_DEFAULT_WORKERS = 8
#: Database connections left for what reads the store beside the server (``mp3rl report``, ``psql``, MLflow's job
#: runner).
READER_CONNECTIONS = 20
#: MLflow's switch for its job runner (a separate process that runs GenAI scorers and trace archival and polls the
#: database while idle): the platform logs training runs only, so the server runs without it unless this variable is
#: set in its environment.
JOB_EXECUTION_ENV = "MLFLOW_SERVER_ENABLE_JOB_EXECUTION"
#: MLflow's variables for its SQLAlchemy engine (``mlflow.environment_variables``), read by every worker.
POOL_SIZE_ENV = "MLFLOW_SQLALCHEMYSTORE_POOL_SIZE"
MAX_OVERFLOW_ENV = "MLFLOW_SQLALCHEMYSTORE_MAX_OVERFLOW"


def available_cpus() -> int:
    """CPU cores this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def available_memory_bytes() -> int:
    """Memory available to new processes now (``MemAvailable`` of the kernel, via psutil), bytes."""
    import psutil

    return int(psutil.virtual_memory().available)


def default_workers(cpus: int | None = None, memory_bytes: int | None = None) -> int:
    """Server workers for this machine: one per CPU core (a worker is one Python process, busy on one core while it
    serves), fewer where half the available memory (the other half is left to the database and the rest of the
    machine) does not hold :data:`WORKER_MEMORY_BYTES` per worker; 1 to :data:`MAX_DEFAULT_WORKERS`.

    Args:
        cpus: cores (default :func:`available_cpus`); memory_bytes: available memory (default
            :func:`available_memory_bytes`).
    """
    cpus = available_cpus() if cpus is None else cpus
    memory_bytes = available_memory_bytes() if memory_bytes is None else memory_bytes
    by_memory = (memory_bytes // 2) // WORKER_MEMORY_BYTES
    return int(max(1, min(cpus, by_memory, MAX_DEFAULT_WORKERS)))


@dataclass(frozen=True)
class ServerSizing:
    """The workers of ``mlflow server`` and the database connection pool of each.

    Attributes:
        workers: uvicorn worker processes (>= 1).
        pool_size: connections each worker keeps (SQLAlchemy's ``pool_size``): :data:`THREADS_PER_WORKER`, so that
            every request a worker runs at once has one and none waits on the pool.
        max_overflow: connections a worker may open beyond ``pool_size`` at a peak (:data:`POOL_OVERFLOW`).
        chosen: how ``workers`` was chosen, for the start line ("--workers" or the machine's figures).
    """

    workers: int
    pool_size: int = THREADS_PER_WORKER
    max_overflow: int = POOL_OVERFLOW
    chosen: str = "--workers"

    @classmethod
    def for_machine(cls, workers: int | None = None) -> ServerSizing:
        """``workers`` as given (``--workers``; :class:`ServerError` naming it when < 1), else
        :func:`default_workers` of this machine."""
        if workers is not None:
            if workers < 1:
                raise ServerError(f"--workers: expected at least 1 worker, got {workers}")
            return cls(int(workers))
        cpus, memory = available_cpus(), available_memory_bytes()
        return cls(
            default_workers(cpus, memory),
            chosen=f"default for {cpus} CPU cores and {memory / 2**30:.1f} GiB available memory",
        )

    @property
    def database_connections(self) -> int:
        """Connections the server may hold at most (every worker's pool and overflow)."""
        return self.workers * (self.pool_size + self.max_overflow)

    def env(self) -> dict[str, str]:
        """The variables that size MLflow's connection pool (the server's environment)."""
        return {POOL_SIZE_ENV: str(self.pool_size), MAX_OVERFLOW_ENV: str(self.max_overflow)}

    @property
    def postgres_connections(self) -> int:
        """PostgreSQL ``max_connections`` for this server: its :attr:`database_connections` and
        :data:`READER_CONNECTIONS` more, at least PostgreSQL's default 100."""
        return max(100, self.database_connections + READER_CONNECTIONS)

    def describe(self) -> str:
        return (
            f"{self.workers} worker{'s' if self.workers != 1 else ''} ({self.chosen}), each with "
            f"{THREADS_PER_WORKER} request threads and a database pool of {self.pool_size} + {self.max_overflow} "
            f"connections: up to {self.database_connections} database connections"
        )


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def postgres_bin_dir() -> Path:
    """The folder of ``initdb`` / ``pg_ctl`` / ``postgres``: ``$MP3RL_PG_BIN``, else the newest
    ``/usr/lib/postgresql/<version>/bin`` (Debian), else the folder of ``pg_ctl`` on ``PATH``."""
    explicit = os.environ.get("MP3RL_PG_BIN")
    candidates = [Path(explicit)] if explicit else []
    versions = sorted(
        glob.glob("/usr/lib/postgresql/*/bin"),
        key=lambda p: int(Path(p).parent.name) if Path(p).parent.name.isdigit() else 0,
    )
    candidates += [Path(p) for p in reversed(versions)]
    on_path = shutil.which("pg_ctl")
    if on_path:
        candidates.append(Path(on_path).parent)
    for folder in candidates:
        if (folder / "initdb").is_file() and (folder / "pg_ctl").is_file():
            return folder
    raise ServerError(
        "PostgreSQL not found (no initdb/pg_ctl in $MP3RL_PG_BIN, /usr/lib/postgresql/*/bin or on "
        "PATH): install it, e.g. `apt-get install -y postgresql`, or pass --backend-store-uri"
    )


class LocalPostgres:
    """A PostgreSQL cluster in ``directory`` on ``127.0.0.1:port`` with database ``mlflow`` of user ``mp3rl``.

    Args:
        directory: the cluster's folder (``data/``, ``socket/``, ``postgres.log``); created by :meth:`start` with
            ``initdb`` if it holds no cluster yet, reused otherwise.
        port: TCP port; ``None`` picks a free one.
        os_user: the system user running PostgreSQL when this process is root (default ``postgres``); ignored for
            a non-root process, which runs it itself.
        max_connections: PostgreSQL's ``max_connections``: at least the tracking server's
            :attr:`ServerSizing.database_connections` and room for readers (``mp3rl report``, ``psql``).
    """

    def __init__(
        self, directory: str | Path, port: int | None = None, os_user: str = "postgres", max_connections: int = 200
    ):
        self.directory = Path(directory).resolve()
        self.max_connections = max_connections
        self.data = self.directory / "data"
        self.socket_dir = self.directory / "socket"
        self.log = self.directory / "postgres.log"
        self.port = port or free_port()
        self.os_user = os_user if os.geteuid() == 0 else None
        self.bin = postgres_bin_dir()

    @property
    def uri(self) -> str:
        """SQLAlchemy URI of the database (driver psycopg2: ``pip install mp3rl[server]``)."""
        return f"postgresql+psycopg2://{DB_USER}@127.0.0.1:{self.port}/{DB_NAME}"

    def _run(self, *cmd: str, check: bool = True) -> subprocess.CompletedProcess:
        argv = list(cmd)
        if self.os_user is not None:
            argv = ["runuser", "-u", self.os_user, "--", *argv]
        proc = subprocess.run(argv, capture_output=True, text=True, cwd="/")
        if check and proc.returncode != 0:
            raise ServerError(
                f"{' '.join(cmd[:2])} failed (exit {proc.returncode}): {(proc.stderr or proc.stdout).strip()[-1500:]}"
            )
        return proc

    def _hand_over(self) -> None:
        """Make the folder the PostgreSQL user's (it must own its data folder)."""
        if self.os_user is None:
            return
        try:
            entry = pwd.getpwnam(self.os_user)
        except KeyError:
            raise ServerError(
                f"system user {self.os_user!r} does not exist: PostgreSQL refuses to run as root; "
                "install the postgresql package (it creates the user) or create one"
            ) from None
        for root, dirs, files in os.walk(self.directory):
            for name in [root, *(os.path.join(root, d) for d in dirs), *(os.path.join(root, f) for f in files)]:
                os.chown(name, entry.pw_uid, entry.pw_gid)
        # the user must reach the folder through its parents: refuse clearly rather than change their modes
        probe = subprocess.run(
            ["runuser", "-u", self.os_user, "--", "test", "-w", str(self.directory)], capture_output=True
        )
        if probe.returncode != 0:
            raise ServerError(
                f"the PostgreSQL user {self.os_user!r} cannot write to {self.directory} (a parent "
                "folder is not searchable for it): pick a folder it can reach, e.g. under /var/tmp"
            )

    def start(self, timeout_s: float = 120.0) -> LocalPostgres:
        """``initdb`` (first time), ``pg_ctl start`` on 127.0.0.1:port, create the database; returns self."""
        self.directory.mkdir(parents=True, exist_ok=True)
        self.socket_dir.mkdir(exist_ok=True)
        fresh = not (self.data / "PG_VERSION").is_file()
        self._hand_over()
        if fresh:
            self._run(
                str(self.bin / "initdb"),
                "-D",
                str(self.data),
                "-U",
                DB_USER,
                "--auth=trust",
                "-E",
                "UTF8",
                "--locale=C.UTF-8" if _has_c_utf8() else "--locale=C",
                "--no-instructions",
            )
        options = (
            f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.socket_dir} -c max_connections={self.max_connections} "
            "-c fsync=on"
        )
        self._run(
            str(self.bin / "pg_ctl"),
            "-D",
            str(self.data),
            "-l",
            str(self.log),
            "-o",
            options,
            "-w",
            "-t",
            str(int(timeout_s)),
            "start",
        )
        exists = self._psql("postgres", f"SELECT 1 FROM pg_database WHERE datname = '{DB_NAME}'").strip()
        if exists != "1":
            self._run(str(self.bin / "createdb"), "-h", "127.0.0.1", "-p", str(self.port), "-U", DB_USER, DB_NAME)
        return self

    def _psql(self, database: str, sql: str) -> str:
        return self._run(
            str(self.bin / "psql"), "-h", "127.0.0.1", "-p", str(self.port), "-U", DB_USER, "-d", database, "-tAc", sql
        ).stdout

    @property
    def running(self) -> bool:
        return self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "status", check=False).returncode == 0

    def stop(self) -> None:
        """``pg_ctl stop -m fast`` (open connections are closed; committed data is kept)."""
        if (self.data / "postmaster.pid").is_file():
            self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop", check=False)

    def __enter__(self) -> LocalPostgres:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


@contextlib.contextmanager
def throwaway_postgres(port: int | None = None, prefix: str = "mp3rl-pg-", max_connections: int | None = None):
    """A :class:`LocalPostgres` in a new temp folder, started; stopped and deleted on exit (tests, trials).
    ``max_connections``: default what a :class:`TrackingServer` of this machine's default size needs."""
    directory = tempfile.mkdtemp(prefix=prefix)
    if max_connections is None:
        max_connections = ServerSizing.for_machine().postgres_connections
    database = LocalPostgres(directory, port=port, max_connections=max_connections)
    try:
        yield database.start()
    finally:
        database.stop()
        shutil.rmtree(directory, ignore_errors=True)


def _has_c_utf8() -> bool:
    try:
        out = subprocess.run(["locale", "-a"], capture_output=True, text=True).stdout.lower()
    except OSError:
        return False
    return "c.utf8" in out or "c.utf-8" in out


#: MLflow's client variables (``mlflow.environment_variables``): every request of the MLflow client carries them as
#: HTTP basic authentication; the sweep hands them to its Ray workers (:func:`credentials_env`).
USERNAME_ENV = "MLFLOW_TRACKING_USERNAME"
PASSWORD_ENV = "MLFLOW_TRACKING_PASSWORD"
#: MLflow's server-side variables for the admin user that basic-auth creates on its first start.
ADMIN_USERNAME_ENV = "MLFLOW_AUTH_ADMIN_USERNAME"
ADMIN_PASSWORD_ENV = "MLFLOW_AUTH_ADMIN_PASSWORD"
DEFAULT_ADMIN_USERNAME = "admin"


def read_admin_password(password_file: str | Path | None) -> str:
    """The admin password: the first line of ``password_file`` (whitespace stripped), else ``$MLFLOW_AUTH_ADMIN_
    PASSWORD``; :class:`ServerError` naming both sources when neither gives one. MLflow itself refuses passwords
    under 12 characters, which it reports when the server starts."""
    if password_file is not None:
        path = Path(password_file)
        try:
            lines = path.read_text().splitlines()
        except OSError as err:
            raise ServerError(f"--admin-password-file: cannot read {path}: {err.strerror}") from None
        password = lines[0].strip() if lines else ""
        if not password:
            raise ServerError(f"--admin-password-file: {path} is empty (the password is its first line)")
        return password
    password = os.environ.get(ADMIN_PASSWORD_ENV, "")
    if not password:
        raise ServerError(
            f"authentication is on, but no admin password: set {ADMIN_PASSWORD_ENV} or pass "
            "--admin-password-file FILE (or --insecure-no-auth to serve without authentication)"
        )
    return password


@dataclass
class ServerAuth:
    """MLflow basic authentication for a :class:`TrackingServer`.

    Attributes:
        folder: holds MLflow's auth configuration (``basic_auth.ini``), its user store (``basic_auth.db``: users,
            password hashes, permissions) and the server's session secret (``secret_key``, mode 0600; kept so that
            a restart keeps browser sessions). Kept across restarts: the admin is created only on the first start,
            later starts keep the users and passwords it holds.
        admin_password: the password of ``admin_username`` for that first start (never written by mp3rl); ``None``
            once the user store exists.
        default_permission: what an authenticated user may do on experiments and runs nobody granted them
            (MLflow's ``READ``: everyone reads, only a run's creator and admins change it).
    """

    folder: Path
    admin_password: str | None
    admin_username: str = DEFAULT_ADMIN_USERNAME
    default_permission: str = "READ"

    def config_file(self) -> Path:
        """Write (again) ``basic_auth.ini`` without any password; returns its path."""
        self.folder.mkdir(parents=True, exist_ok=True)
        ini = self.folder / "basic_auth.ini"
        ini.write_text(
            "[mlflow]\n"
            f"default_permission = {self.default_permission}\n"
            f"database_uri = sqlite:///{(self.folder / 'basic_auth.db').resolve()}\n"
            f"admin_username = {self.admin_username}\n"
            "authorization_function = mlflow.server.auth:authenticate_request_basic_auth\n"
        )
        return ini

    def secret_key(self) -> str:
        """The server's session secret (Flask's CSRF protection needs a static one): made once, mode 0600."""
        path = self.folder / "secret_key"
        if not path.is_file():
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(secrets.token_hex(32))
        return path.read_text().strip()

    def server_env(self) -> dict[str, str]:
        """The variables the ``mlflow server`` process needs for basic-auth (its environment only)."""
        env = {
            "MLFLOW_AUTH_CONFIG_PATH": str(self.config_file()),
            ADMIN_USERNAME_ENV: self.admin_username,
            "MLFLOW_FLASK_SERVER_SECRET_KEY": self.secret_key(),
        }
        if self.admin_password is not None:
            env[ADMIN_PASSWORD_ENV] = self.admin_password
        return env

    @classmethod
    def for_server(cls, folder: str | Path, password_file: str | Path | None) -> ServerAuth:
        """The auth of ``mp3rl server``: the admin password from :func:`read_admin_password`, needed only while
        ``folder`` holds no user store yet; the admin's name from ``$MLFLOW_AUTH_ADMIN_USERNAME`` (default
        ``admin``)."""
        folder = Path(folder).resolve()
        try:
            password: str | None = read_admin_password(password_file)
        except ServerError:
            if password_file is not None or not (folder / "basic_auth.db").is_file():
                raise
            password = None
        return cls(folder, password, os.environ.get(ADMIN_USERNAME_ENV) or DEFAULT_ADMIN_USERNAME)


def server_command(
    backend_uri: str,
    artifacts: str | Path,
    host: str = "127.0.0.1",
    port: int = 5000,
    workers: int = 1,
    auth: bool = False,
) -> list[str]:
    """The ``mlflow server`` command line (artifacts proxied by the server from ``artifacts``; ``auth``: MLflow's
    ``basic-auth`` app). No secret is on it: :meth:`ServerAuth.server_env` passes them.

    With more than one worker, uvicorn's supervisor pings each worker and kills one that does not answer within
    ``--timeout-worker-healthcheck`` seconds (5 by default), dropping every request it holds; a worker busy with
    its 40 request threads on a loaded machine misses 5 s, so the server gives it :data:`WORKER_HEALTHCHECK_S`."""
    uvicorn = ["--uvicorn-opts", f"--timeout-worker-healthcheck {WORKER_HEALTHCHECK_S}"] if workers > 1 else []
    return [
        sys.executable,
        "-m",
        "mlflow",
        "server",
        "--backend-store-uri",
        backend_uri,
        "--serve-artifacts",
        "--artifacts-destination",
        str(Path(artifacts).resolve()),
        "--host",
        host,
        "--port",
        str(port),
        "--workers",
        str(workers),
        *uvicorn,
        *(["--app-name", "basic-auth"] if auth else []),
    ]


class TrackingServer:
    """``mlflow server`` in its own process group; :meth:`start` waits until ``/health`` answers.

    Args:
        backend_uri: the database (``postgresql://...``; any SQLAlchemy URI MLflow accepts).
        artifacts: the folder the server stores artifacts in (clients reach it through the server).
        host: bind address (127.0.0.1 by default); port: TCP port.
        log_path: where the server's output goes (default ``<artifacts>/../mlflow-server.log``).
        auth: MLflow's basic authentication (:class:`ServerAuth`), or ``None`` for none.
        sizing: workers and connection pool (default :meth:`ServerSizing.for_machine`); a database of one's own
            must accept :attr:`ServerSizing.database_connections` connections.
    """

    def __init__(
        self,
        backend_uri: str,
        artifacts: str | Path,
        host: str = "127.0.0.1",
        port: int | None = None,
        log_path: str | Path | None = None,
        auth: ServerAuth | None = None,
        sizing: ServerSizing | None = None,
    ):
        self.backend_uri, self.artifacts, self.host, self.auth = backend_uri, Path(artifacts).resolve(), host, auth
        self.sizing = sizing or ServerSizing.for_machine()
        self.port = port or free_port(host if host not in ("0.0.0.0", "::") else "127.0.0.1")
        self.log_path = Path(log_path) if log_path else self.artifacts.parent / "mlflow-server.log"
        self.proc: subprocess.Popen | None = None

    @property
    def uri(self) -> str:
        """The tracking URI clients use (``http://HOST:PORT``; 127.0.0.1 for a server bound to every interface)."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}"

    def start(self, timeout_s: float = 300.0) -> TrackingServer:
        """Start the server, wait for ``GET /health`` = OK (the first start also creates MLflow's tables)."""
        if "postgresql" in self.backend_uri.split(":", 1)[0]:
            try:
                import psycopg2  # noqa: F401
            except ImportError:
                raise ServerError(
                    "the PostgreSQL driver is missing: pip install 'mp3rl[server]' (psycopg2-binary)"
                ) from None
        if self.auth is not None:
            try:
                import flask_wtf  # noqa: F401  (MLflow's basic-auth app refuses to start without it)
            except ImportError:
                raise ServerError("authentication needs Flask-WTF: pip install 'mp3rl[server]'") from None
        self.artifacts.mkdir(parents=True, exist_ok=True)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        env = {
            JOB_EXECUTION_ENV: "false",  # unless the environment asks for MLflow's job runner
            **os.environ,
            **self.sizing.env(),
            **(self.auth.server_env() if self.auth is not None else {}),
        }
        log = open(self.log_path, "ab")
        try:
            self.proc = subprocess.Popen(
                server_command(
                    self.backend_uri,
                    self.artifacts,
                    self.host,
                    self.port,
                    workers=self.sizing.workers,
                    auth=self.auth is not None,
                ),
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        finally:
            log.close()
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise ServerError(
                    f"mlflow server exited with status {self.proc.returncode} while starting; its "
                    f"log {self.log_path} ends:\n{_tail(self.log_path)}"
                )
            if self.healthy():
                return self
            time.sleep(0.5)
        self.stop()
        raise ServerError(
            f"mlflow server did not answer on {self.uri}/health within {timeout_s:g} s; its log "
            f"{self.log_path} ends:\n{_tail(self.log_path)}"
        )

    def healthy(self) -> bool:
        try:
            with urllib.request.urlopen(f"{self.uri}/health", timeout=2) as response:
                return response.status == 200 and b"OK" in response.read()
        except OSError:
            return False

    def stop(self) -> None:
        """SIGTERM the server's process group, SIGKILL what is left after 10 s."""
        if self.proc is not None:
            stop_group(self.proc)
            self.proc = None

    def restart(self, down_s: float = 0.0, timeout_s: float = 300.0) -> None:
        """Stop, stay down ``down_s`` seconds, start again on the same port."""
        self.stop()
        time.sleep(down_s)
        self.start(timeout_s)

    def __enter__(self) -> TrackingServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _tail(path: Path, chars: int = 2000) -> str:
    try:
        return path.read_text(errors="replace")[-chars:]
    except OSError:
        return "(no log)"


def serve(
    backend_uri: str | None,
    postgres_dir: str | Path,
    artifacts: str | Path,
    host: str = "127.0.0.1",
    port: int = 5000,
    postgres_port: int | None = None,
    auth: ServerAuth | None = None,
    workers: int | None = None,
) -> int:
    """``mp3rl server``: the database (``backend_uri``, or a :class:`LocalPostgres` in ``postgres_dir``) and the
    tracking server (with ``auth``, MLflow's basic authentication; ``workers`` worker processes, default
    :func:`default_workers`, each with its connection pool: :class:`ServerSizing`) until Ctrl-C / SIGTERM; then both
    are stopped. Returns the exit status."""
    stopping = {"flag": False}

    def on_signal(signum, frame):
        stopping["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    database = None
    server = None
    try:
        sizing = ServerSizing.for_machine(workers)
        print(f"mp3rl server: {sizing.describe()}", flush=True)
        if backend_uri is None:
            database = LocalPostgres(
                postgres_dir, port=postgres_port, max_connections=sizing.postgres_connections
            ).start()
            print(
                f"mp3rl server: PostgreSQL in {database.directory} on 127.0.0.1:{database.port} "
                f"(max_connections {database.max_connections})",
                flush=True,
            )
        else:
            print(
                f"mp3rl server: the database must accept {sizing.database_connections} connections from this server "
                "(PostgreSQL: max_connections)",
                flush=True,
            )
        uri = backend_uri or database.uri
        server = TrackingServer(
            uri,
            artifacts,
            host,
            port,
            log_path=Path(artifacts).resolve().parent / "mlflow-server.log",
            auth=auth,
            sizing=sizing,
        ).start()
        shown = server.uri if host not in ("0.0.0.0", "::") else f"http://{socket.gethostname()}:{server.port}"
        login = (
            f"; authentication on (users in {auth.folder}; clients set {USERNAME_ENV} and {PASSWORD_ENV})"
            if auth is not None
            else "; no authentication"
        )
        print(
            f"mp3rl server: MLflow tracking server on {server.uri} (store {_redact(uri)}, artifacts "
            f"{server.artifacts}, log {server.log_path}){login}; sweeps: tracking_uri: {shown}; Ctrl-C stops it",
            flush=True,
        )
        while not stopping["flag"] and server.proc is not None and server.proc.poll() is None:
            time.sleep(0.2)
        crashed = not stopping["flag"]
        if crashed:
            print(
                f"mp3rl server: mlflow server exited; its log {server.log_path} ends:\n{_tail(server.log_path)}",
                file=sys.stderr,
                flush=True,
            )
        return 1 if crashed else 0
    except ServerError as err:
        print(f"mp3rl server: error: {err}", file=sys.stderr, flush=True)
        return 1
    finally:
        if server is not None:
            server.stop()
        if database is not None:
            database.stop()
        for s, handler in old.items():
            signal.signal(s, handler)
        print("mp3rl server: stopped", flush=True)


def _redact(uri: str) -> str:
    """The URI without a password (``user:secret@`` -> ``user:***@``)."""
    scheme, sep, rest = uri.partition("://")
    if sep and "@" in rest:
        creds, at, host = rest.partition("@")
        if ":" in creds:
            creds = creds.split(":", 1)[0] + ":***"
        return f"{scheme}://{creds}@{host}"
    return uri


def _is_http(uri: str) -> bool:
    return uri.split(":", 1)[0].lower() in ("http", "https")


def credentials_problem(tracking_uri: str, timeout_s: float = 10.0) -> str | None:
    """``None`` if the MLflow client's credentials (:data:`USERNAME_ENV`, :data:`PASSWORD_ENV`) are what the
    tracking server at ``tracking_uri`` wants (or it wants none, or the URI is no server), else one line naming the
    variable to set or fix.

    One authenticated request (``experiments/search``, 1 result) with the credentials MLflow's client would send.
    A server that does not answer gives ``None``: whether it is down for long is the retrying client's business
    (:mod:`mp3rl.platform.mlflow_retry`)."""
    if not _is_http(tracking_uri):
        return None
    user, password = os.environ.get(USERNAME_ENV), os.environ.get(PASSWORD_ENV)
    if bool(user) != bool(password):
        missing = PASSWORD_ENV if user else USERNAME_ENV
        return f"{missing} is not set ({USERNAME_ENV} and {PASSWORD_ENV} go together)"
    url = tracking_uri.rstrip("/") + "/api/2.0/mlflow/experiments/search?" + urllib.parse.urlencode({"max_results": 1})
    request = urllib.request.Request(url)
    if user:
        token = base64.b64encode(f"{user}:{password}".encode()).decode()
        request.add_header("Authorization", f"Basic {token}")
    try:
        with urllib.request.urlopen(request, timeout=timeout_s):
            return None
    except urllib.error.HTTPError as err:
        if err.code == 401 and not user:
            return f"the tracking server {tracking_uri} requires authentication: set {USERNAME_ENV} and {PASSWORD_ENV}"
        if err.code == 401:
            return f"{USERNAME_ENV} / {PASSWORD_ENV}: the tracking server {tracking_uri} rejects user {user!r}"
        if err.code == 403:
            return f"{USERNAME_ENV}: user {user!r} may not read experiments on {tracking_uri} (ask its admin)"
        return None
    except (OSError, ValueError):
        return None


def credentials_env() -> dict[str, str]:
    """The MLflow client credentials of this process (:data:`USERNAME_ENV`, :data:`PASSWORD_ENV`, where set), for
    the trial processes of a sweep on a cluster (:func:`mp3rl.platform.ray_cluster.adopt_credentials`): every
    trial on every node then authenticates as the driver does."""
    return {name: os.environ[name] for name in (USERNAME_ENV, PASSWORD_ENV) if os.environ.get(name)}
