"""The study server's lifecycle for the load bench and the fault tests: a fresh database, gunicorn started on
a port (through scripts/serve.sh or alone), waited on until it answers, stopped or killed, started again.
"""

from __future__ import annotations

import argparse
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import requests
from sqlalchemy.exc import SQLAlchemyError

from study.testing import PG_ADMIN_URL, fresh_postgres_database

REPO = Path(__file__).resolve().parents[1]
DATABASES = ("sqlite", "postgres")  # the kinds database() makes
# gunicorn's rule of thumb: two workers per core the process may run on, and one more
DEFAULT_WORKERS = 2 * (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1) + 1
READY_POLL_S = 0.3
READY_TIMEOUT_S = 180.0
STOP_TIMEOUT_S = 30.0


class ServerError(RuntimeError):
    """A server that does not start, or a database that cannot be made for it; the message has the log."""


def database_list(text: str) -> tuple[str, ...]:
    """The databases of a comma-separated option (`--db sqlite,postgres`), blanks dropped."""
    return tuple(d.strip() for d in text.split(",") if d.strip())


def add_server_arguments(parser: argparse.ArgumentParser, *, workers: int, threads: int) -> None:
    """The options of a bench that serves the study: --db (databases, DATABASES by default), --workers and
    --threads (gunicorn's, defaulting to the bench config's)."""
    parser.add_argument(
        "--db", type=database_list, default=",".join(DATABASES), help="comma-separated: sqlite, postgres"
    )
    parser.add_argument("--workers", type=int, default=workers)
    parser.add_argument("--threads", type=int, default=threads)


def databases_problem(databases: tuple[str, ...]) -> str | None:
    """What is wrong with a bench's `databases` (none, or one that is not in DATABASES); None when nothing."""
    if not databases or any(d not in DATABASES for d in databases):
        return f"databases: expected some of {list(DATABASES)}, got {list(databases)}"
    return None


@contextmanager
def database(kind: str, workdir: Path, *, pg_admin_url: str = PG_ADMIN_URL) -> Iterator[str]:
    """A fresh database URL: a SQLite file in `workdir`, or a PostgreSQL database made and dropped here."""
    if kind == "sqlite":
        yield f"sqlite:///{workdir / 'study.db'}"
        return
    with ExitStack() as stack:
        try:
            url = stack.enter_context(fresh_postgres_database(pg_admin_url, prefix="study_load"))
        except SQLAlchemyError as exc:
            raise ServerError(f"PostgreSQL at {pg_admin_url} cannot create a database: {exc}") from exc
        yield url


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class Launch:
    """How to start the server: its database, stimuli and secret key, gunicorn's processes, the port."""

    database_url: str
    stimuli_dir: Path
    workdir: Path  # its log and access log go here
    secret_key: str
    workers: int
    threads: int = 4
    port: int = 0  # 0: a free port, chosen at the start
    through_serve_sh: bool = True  # False: gunicorn alone, on a database already prepared
    ready_timeout_s: float = READY_TIMEOUT_S
    # the checkout whose scripts/serve.sh and code run (bench/restart.py times an older copy against this one)
    repo: Path = REPO
    extra_env: tuple[tuple[str, str], ...] = ()  # more environment, e.g. the login throttle's storage


@dataclass
class Server:
    """gunicorn in its own process group, answering at `url`."""

    launch: Launch
    url: str
    process: subprocess.Popen
    log_path: Path
    access_log: Path

    def log_tail(self, n_lines: int = 30) -> str:
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n_lines:])

    def stop(self, sig: int = signal.SIGTERM, *, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Signal the whole group (master and workers); SIGKILL if it has not ended within timeout_s."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, sig)
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=timeout_s)

    def kill(self) -> None:
        """SIGKILL to master and workers at once, requests in flight: a crash."""
        self.stop(signal.SIGKILL)

    def restart(self) -> Server:
        """Stop it if it still runs, and start it again on the same port with the same settings."""
        self.stop()
        return start_server(self.launch)


def _command(launch: Launch) -> list[str]:
    if launch.through_serve_sh:
        return ["bash", str(launch.repo / "scripts" / "serve.sh")]
    return [sys.executable, "-m", "gunicorn", "-c", str(launch.repo / "gunicorn.conf.py"), "study.wsgi:app"]


def wait_until_ready(server: Server, timeout_s: float) -> None:
    """Until GET / answers 200; ServerError with the log when the process ends or time runs out first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            raise ServerError(
                f"the server exited with {server.process.returncode} before serving:\n{server.log_tail()}"
            )
        try:
            if requests.get(server.url + "/", timeout=5).status_code == 200:
                return
        except requests.RequestException:
            pass
        time.sleep(READY_POLL_S)
    server.kill()
    raise ServerError(f"the server did not answer GET / with 200 within {timeout_s} s:\n{server.log_tail()}")


def start_server(launch: Launch) -> Server:
    """Start gunicorn on 127.0.0.1 (serve.sh first prepares the database); wait until `/` answers."""
    server = spawn_server(launch)
    wait_until_ready(server, launch.ready_timeout_s)
    return server


def spawn_server(launch: Launch) -> Server:
    """Start gunicorn on 127.0.0.1 (through serve.sh unless told otherwise) without waiting for it."""
    if launch.port == 0:
        launch = replace(launch, port=free_port())
    port = launch.port
    log_path, access_log = launch.workdir / f"serve-{port}.log", launch.workdir / f"access-{port}.log"
    env = os.environ | {
        "STUDY_DATABASE_URL": launch.database_url,
        "STUDY_SECRET_KEY": launch.secret_key,
        "STUDY_STIMULI_DIR": str(launch.stimuli_dir),
        "STUDY_RESEARCHER_PASSWORD": secrets.token_urlsafe(16),
        "HOST": "127.0.0.1",
        "PORT": str(port),
        "STUDY_WORKERS": str(launch.workers),
        "STUDY_THREADS": str(launch.threads),
        "STUDY_ACCESS_LOG": str(access_log),
        "STUDY_LOG_LEVEL": "warning",
        "STUDY_SESSION_COOKIE_SECURE": "0",  # plain http on loopback
        # the launch's checkout first on the path, run by this interpreter (an archived copy has no .venv)
        "PYTHONPATH": str(launch.repo),
        "PY": sys.executable,
        **dict(launch.extra_env),
    }
    with log_path.open("ab") as log:
        process = subprocess.Popen(
            _command(launch),
            cwd=launch.repo,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    return Server(launch, f"http://127.0.0.1:{port}", process, log_path, access_log)
