"""Restart time of the study server: gunicorn (through scripts/serve.sh) SIGKILLed as a whole, started again,
and timed from the kill to the first served page (`GET /` 200) and to `GET /readyz` 200, on SQLite and
PostgreSQL.

`python -m bench.restart [--repeats 5] [--db sqlite,postgres] [--workers N] [--repo DIR] [--out FILE.json]`

`--repo DIR` times another checkout's serve.sh and code with this interpreter (e.g. the code before a change:
`git archive HEAD | tar -x -C /tmp/before`, then `--repo /tmp/before`); a checkout without `/readyz` reports
null for it. The first start of each database is not timed (it creates the tables and loads the stimuli).
"""

from __future__ import annotations

import argparse
import secrets
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import requests

from bench.report import machine, machine_line, write_report
from bench.server import (
    DATABASES,
    DEFAULT_WORKERS,
    REPO,
    Launch,
    Server,
    ServerError,
    add_server_arguments,
    database,
    databases_problem,
    spawn_server,
    start_server,
)
from study.testing import write_stimulus_folder

POLL_S = 0.01  # between two attempts; a refused connection returns at once
REQUEST_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class RestartConfig:
    repeats: int = 5
    databases: tuple[str, ...] = DATABASES
    workers: int = DEFAULT_WORKERS
    threads: int = 4
    repo: Path = REPO
    stimuli_dir: Path | None = None  # None: the fixture folder of study/testing.py
    timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.repeats < 1:
            raise ValueError(f"repeats: must be at least 1, got {self.repeats}")
        if (problem := databases_problem(self.databases)) is not None:
            raise ValueError(problem)
        if not (self.repo / "scripts" / "serve.sh").is_file():
            raise ValueError(f"repo: {self.repo} has no scripts/serve.sh")


def _status(url: str) -> int | None:
    """The status of GET url, None while nothing answers (refused, reset, timed out)."""
    try:
        return requests.get(url, timeout=REQUEST_TIMEOUT_S, allow_redirects=False).status_code
    except requests.RequestException:
        return None


def time_until(server: Server, path: str, t0: float, deadline: float) -> float | None:
    """Seconds from t0 until GET path answers 200; None when the server answers 404 (no such route)."""
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            raise ServerError(f"the server exited with {server.process.returncode}:\n{server.log_tail()}")
        status = _status(server.url + path)
        if status == 200:
            return time.monotonic() - t0
        if status == 404:
            return None
        time.sleep(POLL_S)
    raise ServerError(f"GET {path} did not answer 200 within the deadline:\n{server.log_tail()}")


def one_restart(server: Server, timeout_s: float) -> tuple[Server, dict]:
    """SIGKILL the whole server, start it again on the same port; the times to `/` and `/readyz`."""
    server.kill()
    t0 = time.monotonic()
    server = spawn_server(server.launch)
    deadline = t0 + timeout_s
    page_s = time_until(server, "/", t0, deadline)
    ready_s = time_until(server, "/readyz", t0, deadline)
    return server, {"first_page_s": page_s, "readyz_s": ready_s}


def _summary(values: list[float | None]) -> dict | None:
    known = [v for v in values if v is not None]
    if not known:
        return None
    return {
        "median_s": round(statistics.median(known), 3),
        "min_s": round(min(known), 3),
        "max_s": round(max(known), 3),
    }


def run_database(kind: str, config: RestartConfig, stimuli_dir: Path, workdir: Path) -> dict:
    with database(kind, workdir) as url:
        launch = Launch(
            database_url=url,
            stimuli_dir=stimuli_dir,
            workdir=workdir,
            secret_key=secrets.token_hex(32),
            workers=config.workers,
            threads=config.threads,
            repo=config.repo,
            ready_timeout_s=config.timeout_s,
        )
        server = start_server(launch)  # its launch has the port it chose: restarts reuse it
        runs = []
        try:
            for _ in range(config.repeats):
                server, times = one_restart(server, config.timeout_s)
                runs.append(times)
        finally:
            server.stop()
    return {
        "database": kind,
        "runs": runs,
        "first_page": _summary([r["first_page_s"] for r in runs]),
        "readyz": _summary([r["readyz_s"] for r in runs]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=RestartConfig.repeats)
    add_server_arguments(parser, workers=RestartConfig.workers, threads=RestartConfig.threads)
    parser.add_argument("--repo", type=Path, default=REPO, help="the checkout to time (default this one)")
    parser.add_argument("--stimuli", type=Path, default=None, help="a stimulus folder (default: fixture)")
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "out" / "restart.json")
    args = parser.parse_args(argv)
    config = RestartConfig(
        repeats=args.repeats,
        databases=args.db,
        workers=args.workers,
        threads=args.threads,
        repo=args.repo.resolve(),
        stimuli_dir=args.stimuli.resolve() if args.stimuli else None,
    )
    print(f"restart: {config.repo}, gunicorn {config.workers} workers x {config.threads} threads, "
          f"{config.repeats} kills per database; {machine_line()}")  # fmt: skip
    results = []
    with tempfile.TemporaryDirectory(prefix="study-restart-") as tmp:
        workdir = Path(tmp)
        stimuli_dir = config.stimuli_dir
        if stimuli_dir is None:
            stimuli_dir = write_stimulus_folder(workdir / "stimuli", study_id="restart").parent
        for kind in config.databases:
            result = run_database(kind, config, stimuli_dir, workdir)
            results.append(result)
            page, ready = result["first_page"], result["readyz"]
            ready_text = "no /readyz" if ready is None else f"{ready['median_s']} s (max {ready['max_s']})"
            print(f"  {kind:9s} kill -> first page: median {page['median_s']} s (min {page['min_s']}, "
                  f"max {page['max_s']}); kill -> /readyz 200: {ready_text}")  # fmt: skip
    report = {
        "config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(config).items()},
        "machine": machine(),
        "results": results,
    }
    write_report(args.out, report)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
