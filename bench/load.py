"""Load test of the study app: simulated participants over loopback against gunicorn (scripts/serve.sh,
several workers) on SQLite (WAL) and PostgreSQL; latency per route, then a check from the database that
nothing was lost.

`python bench/load.py [--participants 200] [--db sqlite,postgres] [--think-scale 1] [--out FILE.json]`

Each participant is a thread with its own cookie jar that walks the whole flow as a browser would (entry with
PROLIFIC_PID, consent, the sound check by counting the beeps in its WAV, 15 trials with their media, playback
events and answers, the attention checks, the end page) with think times, retries with backoff on connection
errors and 5xx, duplicate and double-clicked submissions, reloads, a second tab, and abandoned sessions. The
run is bounded by --participants and --max-duration-s. Exit status 0 when the database verification passes
and the latency target is met, 1 when the verification fails, 2 when only the latency target is missed.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import importlib.util
import io
import json
import os
import platform
import re
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
import wave
from collections import Counter, defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import timedelta
from pathlib import Path

import numpy as np
import requests
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from study.allocation import list_fill
from study.db import make_engine
from study.definition import DEFAULT_DEFINITION, StudyDefinition, load_definition
from study.models import Participant, Rating, Stimulus, Study, Trial, TrialSlot, utcnow

REPO = Path(__file__).resolve().parents[1]
PG_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
DATABASES = ("sqlite", "postgres")
SUBMIT_ROUTE = "POST /p/trial/<i>"
CSRF_RE = re.compile(r'name="csrf_token"[^>]*value="([^"]+)"')
CONFIG_RE = re.compile(r'<script id="trial-config" type="application/json">(.*?)</script>', re.S)
ACCESS_RE = re.compile(r'"(?P<method>[A-Z]+) (?P<path>\S+) HTTP/[\d.]+" (?P<status>\d{3}) \S+ (?P<ms>\d+)ms')
ROUTES = (  # (pattern, template); the first match names a request in the report
    (re.compile(r"^/$"), "/"),
    (re.compile(r"^/p/trial/\d+/events$"), "/p/trial/<i>/events"),
    (re.compile(r"^/p/trial/\d+$"), "/p/trial/<i>"),
    (re.compile(r"^/p/check/[^/]+$"), "/p/check/<id>"),
    (re.compile(r"^/m/[^/]+$"), "/m/<token>"),
)
POSITIONS = ("left", "centre", "right")
SCREEN_PX = (1280, 800)


class LoadError(ValueError):
    """A load run that cannot start or a participant that met an answer the flow does not allow."""


@dataclass(frozen=True)
class LoadConfig:
    """One load run. Think times are seconds at think_scale 1, a participant who hears every clip, replays
    some and rates the nine questions in 12-30 s (about half the 72 s a trial the welcome page announces)."""

    participants: int = 200
    databases: tuple[str, ...] = DATABASES
    workers: int = 2 * (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1) + 1
    threads: int = 4
    think_scale: float = 1.0
    ramp_s: float = 60.0  # arrivals spread uniformly over this many seconds (not scaled)
    consent_think_s: float = 10.0
    instructions_think_s: float = 15.0
    replay_p: float = 0.3  # per trial: the clip played a second time before rating
    rating_think_s: tuple[float, float] = (12.0, 30.0)  # after the clip ended, before submitting
    check_think_s: float = 5.0
    abandon_fraction: float = 0.1  # participants who close the tab at a random trial
    duplicate_p: float = 0.15  # per trial: the same answers submitted again after the confirmation
    double_click_p: float = 0.1  # per trial: two identical submissions in flight at once
    reload_p: float = 0.1  # per trial: the page reloaded (through /p/) before answering
    second_tab_p: float = 0.1  # per participant: the entry link opened again in a fresh browser, mid-study
    max_retries: int = 8
    request_timeout_s: float = 30.0
    max_duration_s: float = 1200.0
    seed: int = 0
    submit_p99_target_ms: float = 200.0
    pg_admin_url: str = PG_ADMIN_URL

    def __post_init__(self) -> None:
        if self.participants < 1:
            raise LoadError(f"participants: must be at least 1, got {self.participants}")
        unknown = [d for d in self.databases if d not in DATABASES]
        if unknown or not self.databases:
            raise LoadError(f"databases: expected some of {list(DATABASES)}, got {list(self.databases)}")
        if self.workers < 1 or self.threads < 1:
            raise LoadError(f"workers and threads: must be at least 1, got {self.workers} and {self.threads}")
        if self.think_scale < 0 or self.ramp_s < 0:
            raise LoadError(f"think_scale and ramp_s: must be >= 0, got {self.think_scale} and {self.ramp_s}")
        lo, hi = self.rating_think_s
        if not 0 <= lo <= hi:
            raise LoadError(f"rating_think_s: expected 0 <= low <= high, got {self.rating_think_s}")
        for name in (
            "abandon_fraction",
            "replay_p",
            "duplicate_p",
            "double_click_p",
            "reload_p",
            "second_tab_p",
        ):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise LoadError(f"{name}: must be a probability in 0..1, got {value}")
        if self.max_retries < 0 or self.request_timeout_s <= 0 or self.max_duration_s <= 0:
            raise LoadError("max_retries >= 0, request_timeout_s > 0 and max_duration_s > 0 are required")


# ---------------------------------------------------------------- stimuli, databases, the server


def write_stimuli(root: Path) -> Path:
    """The study tests' stimulus folder (tests/study/conftest.py's builder); returns its manifest path."""
    path = REPO / "tests" / "study" / "conftest.py"
    spec = importlib.util.spec_from_file_location("study_test_fixtures", path)
    if spec is None or spec.loader is None:
        raise LoadError(f"{path}: cannot be imported for its stimulus builder")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses in the module look themselves up here
    spec.loader.exec_module(module)
    return module.write_stimulus_folder(root, study_id="load")


@contextmanager
def database(kind: str, workdir: Path, *, pg_admin_url: str = PG_ADMIN_URL) -> Iterator[str]:
    """A fresh database URL: a SQLite file in `workdir`, or a PostgreSQL database made and dropped here."""
    if kind == "sqlite":
        yield f"sqlite:///{workdir / 'study.db'}"
        return
    name = f"study_load_{uuid.uuid4().hex[:12]}"
    admin = create_engine(pg_admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    except Exception as exc:
        admin.dispose()
        raise LoadError(f"PostgreSQL at {pg_admin_url} cannot create a database: {exc}") from exc
    try:
        yield pg_admin_url.rsplit("/", 1)[0] + f"/{name}"
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.dispose()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    """gunicorn started through scripts/serve.sh in its own process group."""

    url: str
    process: subprocess.Popen
    log_path: Path
    access_log: Path

    def log_tail(self, n_lines: int = 30) -> str:
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n_lines:])

    def stop(self, sig: int = signal.SIGTERM, *, timeout_s: float = 30.0) -> None:
        """Signal the whole group (master and workers); SIGKILL if it has not ended within timeout_s."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, sig)
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=timeout_s)


def start_server(
    *,
    database_url: str,
    stimuli_dir: Path,
    workdir: Path,
    secret_key: str,
    workers: int,
    threads: int = 4,
    port: int | None = None,
    through_serve_sh: bool = True,
    ready_timeout_s: float = 180.0,
) -> Server:
    """Run scripts/serve.sh (init-db, load-stimuli, gunicorn) on 127.0.0.1; wait until `/` answers 200.

    `through_serve_sh=False` starts gunicorn alone, with the same settings, on a database already prepared.
    """
    port = port or free_port()
    log_path, access_log = workdir / f"serve-{port}.log", workdir / f"access-{port}.log"
    env = os.environ | {
        "STUDY_DATABASE_URL": database_url,
        "STUDY_SECRET_KEY": secret_key,
        "STUDY_STIMULI_DIR": str(stimuli_dir),
        "STUDY_RESEARCHER_PASSWORD": secrets.token_urlsafe(16),
        "HOST": "127.0.0.1",
        "PORT": str(port),
        "STUDY_WORKERS": str(workers),
        "STUDY_THREADS": str(threads),
        "STUDY_ACCESS_LOG": str(access_log),
        "STUDY_LOG_LEVEL": "warning",
        "STUDY_SESSION_COOKIE_SECURE": "0",  # plain http on loopback
    }
    with log_path.open("ab") as log:
        gunicorn = [sys.executable, "-m", "gunicorn", "-c", str(REPO / "gunicorn.conf.py"), "study.wsgi:app"]
        process = subprocess.Popen(
            ["bash", str(REPO / "scripts" / "serve.sh")] if through_serve_sh else gunicorn,
            cwd=REPO,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    server = Server(f"http://127.0.0.1:{port}", process, log_path, access_log)
    deadline = time.monotonic() + ready_timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise LoadError(
                f"the server exited with {process.returncode} before serving:\n{server.log_tail()}"
            )
        try:
            if requests.get(server.url + "/", timeout=5).status_code == 200:
                return server
        except requests.RequestException:
            pass
        time.sleep(0.3)
    server.stop(signal.SIGKILL)
    raise LoadError(
        f"the server did not answer GET / with 200 within {ready_timeout_s} s:\n{server.log_tail()}"
    )


# ---------------------------------------------------------------- one simulated participant


def route_of(method: str, path: str) -> str:
    path = path.split("?", 1)[0]
    for pattern, template in ROUTES:
        if pattern.match(path):
            return f"{method} {template}"
    return f"{method} {path}"


def count_beeps(wav_bytes: bytes) -> int:
    """Tone bursts in a 16-bit mono WAV: 10 ms frames above a tenth of the peak, counted by rising edge."""
    with wave.open(io.BytesIO(wav_bytes)) as w:
        sr = w.getframerate()
        pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float64)
    frame = sr // 100
    n = len(pcm) // frame
    loud = np.abs(pcm[: n * frame].reshape(n, frame)).max(axis=1) > 0.1 * np.abs(pcm).max()  # (n,)
    return int(np.count_nonzero(loud[1:] & ~loud[:-1]) + loud[0])


def wav_duration_s(wav_bytes: bytes) -> float:
    with wave.open(io.BytesIO(wav_bytes)) as w:
        return w.getnframes() / w.getframerate()


@dataclass
class Recorder:
    """Every attempt's (route, status, ms); status 0 is a connection error or a timeout."""

    samples: list[tuple[str, int, float]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, route: str, status: int, ms: float) -> None:
        with self.lock:
            self.samples.append((route, status, ms))


@dataclass
class Outcome:
    pid: str
    state: str = "started"  # completed, abandoned, cut_off, failed
    detail: str = ""
    confirmed: dict[int, dict[str, dict[str, int]]] = field(default_factory=dict)  # trial_index -> answers
    retries: int = 0
    duplicates: int = 0
    double_clicks: int = 0
    reloads: int = 0
    second_tabs: int = 0


class SimParticipant:
    """One participant's browser: a cookie jar, think times, retries; records each confirmed answer."""

    def __init__(
        self,
        index: int,
        base_url: str,
        config: LoadConfig,
        definition: StudyDefinition,
        recorder: Recorder,
        deadline: float,
    ) -> None:
        self.base, self.config, self.definition = base_url, config, definition
        self.recorder, self.deadline = recorder, deadline
        self.rng = np.random.default_rng([config.seed, index])
        self.http = requests.Session()
        self.params = {
            "PROLIFIC_PID": f"load{index:05d}{secrets.token_hex(4)}",
            "STUDY_ID": "load-study",
            "SESSION_ID": secrets.token_hex(8),
        }
        self.outcome = Outcome(self.params["PROLIFIC_PID"])
        self.abandon_at = (
            int(self.rng.integers(0, definition.n_trials))
            if self.rng.random() < config.abandon_fraction
            else None
        )
        self.second_tab_at = (
            int(self.rng.integers(1, definition.n_trials))
            if self.rng.random() < config.second_tab_p
            else None
        )
        self.fetched: set[str] = set()  # the HTTP cache: media URLs already loaded or prefetched
        self.last_attempts = 0  # of the latest request: > 1 when an earlier attempt may have been stored

    # -- plumbing

    def think(self, seconds: float) -> None:
        time.sleep(seconds * self.config.think_scale)

    def request(
        self, method: str, path: str, *, expect: tuple[int, ...], http: requests.Session | None = None, **kw
    ) -> requests.Response:
        """One request as a browser page would retry it: connection errors and 5xx again with backoff."""
        http = http or self.http
        route = route_of(method, path)
        for attempt in range(self.config.max_retries + 1):
            self.last_attempts = attempt + 1
            t0 = time.perf_counter()
            try:
                r = http.request(
                    method,
                    self.base + path,
                    allow_redirects=False,
                    timeout=self.config.request_timeout_s,
                    **kw,
                )
                status = r.status_code
            except requests.RequestException:
                r, status = None, 0
            self.recorder.add(route, status, (time.perf_counter() - t0) * 1000)
            if r is not None and status < 500:
                if status not in expect:
                    raise LoadError(f"{route}: expected {expect}, got {status}: {r.text[:300]!r}")
                return r
            self.outcome.retries += 1
            time.sleep(min(0.2 * 2**attempt, 5.0))
        raise LoadError(f"{route}: no answer after {self.config.max_retries} retries (last status {status})")

    def follow(self, location: str) -> str:
        """The path of a redirect target (the app answers with relative or absolute URLs)."""
        return location.removeprefix(self.base)

    def past_deadline(self) -> bool:
        return time.monotonic() > self.deadline

    # -- the flow

    def run(self, start_delay_s: float, *, loc: str | None = None) -> Outcome:
        """The whole flow from the entry link, or from `loc` for a participation already under way."""
        time.sleep(start_delay_s)
        try:
            loc = loc or self.enter()
            for _ in range(4 * self.definition.n_trials + 10):
                if self.past_deadline():
                    self.outcome.state = "cut_off"
                    return self.outcome
                if loc == "/p/":
                    loc = self.follow(self.request("GET", "/p/", expect=(302,)).headers["Location"])
                elif loc == "/p/instructions":
                    loc = self.sound_check()
                elif loc.startswith("/p/trial/"):
                    loc = self.trial(int(loc.rsplit("/", 1)[1]))
                    if loc is None:
                        self.outcome.state = "abandoned"
                        return self.outcome
                elif loc.startswith("/p/check/"):
                    loc = self.attention_check(loc.rsplit("/", 1)[1])
                elif loc == "/p/end":
                    page = self.request("GET", "/p/end", expect=(200,))
                    code = self.definition.completion_code
                    if code and code not in page.text:
                        raise LoadError(f"the end page does not show the completion code {code!r}")
                    self.outcome.state = "completed"
                    return self.outcome
                else:
                    raise LoadError(f"unexpected step {loc!r}")
            raise LoadError("the flow did not reach the end page")
        except LoadError as exc:
            self.outcome.state, self.outcome.detail = "failed", str(exc)
        except Exception as exc:  # a bug in the simulation itself must not hide among the results
            self.outcome.state, self.outcome.detail = "failed", f"{type(exc).__name__}: {exc}"
        return self.outcome

    def enter(self) -> str:
        page = self.request("GET", "/", expect=(200,), params=self.params)
        form = {
            "csrf_token": CSRF_RE.search(page.text).group(1),
            "consent": "yes",
            "screen_width": SCREEN_PX[0],
            "screen_height": SCREEN_PX[1],
        } | self.params
        self.think(self.config.consent_think_s)
        r = self.request("POST", "/consent", expect=(302, 409), data=form)
        if r.status_code == 409:
            # a retried consent whose first attempt was stored: the entry link resumes that participation
            r = self.request("GET", "/", expect=(302,), params=self.params)
        return self.follow(r.headers["Location"])

    def sound_check(self) -> str:
        page = self.request("GET", "/p/instructions", expect=(200,))
        token = CSRF_RE.search(page.text).group(1)
        beeps = count_beeps(self.request("GET", "/p/sound-check.wav", expect=(200,)).content)
        self.think(self.config.instructions_think_s)
        r = self.request("POST", "/p/instructions", expect=(302,), data={"csrf_token": token, "beeps": beeps})
        return self.follow(r.headers["Location"])

    def fetch_media(self, urls: list[str]) -> list[bytes]:
        out = []
        for url in urls:
            if url not in self.fetched:
                out.append(self.request("GET", url, expect=(200,)).content)
                self.fetched.add(url)
        return out

    def open_trial(self, index: int) -> dict:
        page = self.request("GET", f"/p/trial/{index}", expect=(200, 302))
        if page.status_code == 302:
            raise LoadError(f"trial {index} redirected to {page.headers['Location']} instead of showing")
        return json.loads(CONFIG_RE.search(page.text).group(1))

    def events(self, config: dict, kinds: list[str], audio_time_s: float) -> None:
        body = {
            "events": [
                {"type": k, "t_client_ms": round(time.monotonic() * 1000, 1), "audio_time_s": audio_time_s}
                for k in kinds
            ]
        }
        self.request(
            "POST",
            config["events_url"],
            expect=(204,),
            json=body,
            headers={"X-CSRFToken": config["csrf_token"]},
        )

    def submit(self, config: dict, body: dict, http: requests.Session | None = None) -> dict:
        """The reply, with "retried" set when an earlier attempt got no answer (and may have been stored)."""
        r = self.request(
            "POST",
            config["submit_url"],
            expect=(200,),
            json=body,
            headers={"X-CSRFToken": config["csrf_token"]},
            http=http,
        )
        return r.json() | {"retried": self.last_attempts > 1}

    def double_click(self, config: dict, body: dict) -> dict:
        """Two identical submissions in flight at once from the same session: one saved, one already_saved."""
        twin = requests.Session()
        twin.cookies.update(self.http.cookies)
        with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
            other = pool.submit(self.submit, config, body, twin)
            mine = self.submit(config, body)
            theirs = other.result()
        statuses = sorted([mine["status"], theirs["status"]])
        expected = ["already_saved", "already_saved"] if mine["retried"] or theirs["retried"] else []
        if statuses not in (["already_saved", "saved"], expected) or mine["next_url"] != theirs["next_url"]:
            raise LoadError(
                f"a double-clicked submission answered {statuses}, expected one saved, one already_saved"
            )
        self.outcome.double_clicks += 1
        return mine

    def trial(self, index: int) -> str | None:
        if self.second_tab_at == index:
            # a fresh browser opening the study link again: it must land on this same trial
            self.http = requests.Session()
            self.fetched.clear()
            r = self.request("GET", "/", expect=(302,), params=self.params)
            resumed = self.follow(
                self.request("GET", self.follow(r.headers["Location"]), expect=(302,)).headers["Location"]
            )
            if resumed != f"/p/trial/{index}":
                raise LoadError(f"a second tab resumed at {resumed}, expected /p/trial/{index}")
            self.outcome.second_tabs += 1
        config = self.open_trial(index)
        if config["trial_index"] != index:
            raise LoadError(f"/p/trial/{index} configures trial {config['trial_index']}")
        media = self.fetch_media([config["audio_url"], *config["motion_urls"]])
        duration_s = wav_duration_s(media[0]) if media else 2.5
        if config["prefetch"]:
            self.fetch_media([config["prefetch"]["audio_url"], *config["prefetch"]["motion_urls"]])
        if self.abandon_at == index:
            return None
        self.events(config, ["play"], 0.0)
        self.think(duration_s)
        self.events(config, ["ended"], duration_s)
        if self.rng.random() < self.config.replay_p:
            self.think(duration_s)
            self.events(config, ["replay", "ended"], duration_s)
        rating_s = float(self.rng.uniform(*self.config.rating_think_s))
        self.think(rating_s)
        if self.rng.random() < self.config.reload_p:
            resumed = self.follow(self.request("GET", "/p/", expect=(302,)).headers["Location"])
            if resumed != f"/p/trial/{index}":
                raise LoadError(f"a reload of trial {index} resumed at {resumed}")
            config = self.open_trial(index)  # a new page: the answers are given again
            self.outcome.reloads += 1
        answers = {
            p: {q: int(self.rng.integers(1, 8)) for q in self.definition.question_ids} for p in POSITIONS
        }
        body = {"answers": answers, "response_time_ms": round(rating_s * 1000)}
        if self.rng.random() < self.config.double_click_p:
            reply = self.double_click(config, body)
        else:
            reply = self.submit(config, body)
            if reply["status"] != "saved" and not (reply["status"] == "already_saved" and reply["retried"]):
                raise LoadError(f"trial {index}: first submission answered {reply['status']!r}")
        self.outcome.confirmed[index] = answers
        if self.rng.random() < self.config.duplicate_p:
            again = self.submit(config, body)
            if again["status"] != "already_saved" or again["next_url"] != reply["next_url"]:
                raise LoadError(f"trial {index}: a resubmission answered {again}, expected already_saved")
            self.outcome.duplicates += 1
        return self.follow(reply["next_url"])

    def attention_check(self, check_id: str) -> str:
        page = self.request("GET", f"/p/check/{check_id}", expect=(200,))
        answer = next(c.answer for c in self.definition.attention_checks if c.id == check_id)
        self.think(self.config.check_think_s)
        r = self.request(
            "POST",
            f"/p/check/{check_id}",
            expect=(302, 409),
            data={"csrf_token": CSRF_RE.search(page.text).group(1), "answer": answer},
        )
        if r.status_code == 409:
            if self.last_attempts == 1:
                raise LoadError(f"attention check {check_id}: 409 at the first attempt: {r.text[:200]!r}")
            return "/p/"  # an earlier attempt was stored: resume from the server's state
        return self.follow(r.headers["Location"])


# ---------------------------------------------------------------- statistics and verification


def latency_table(samples: list[tuple[str, int, float]]) -> dict[str, dict[str, float]]:
    """Per route: answered requests (status < 500), failed attempts by status (0: no answer), percentiles of
    the answered ones."""
    by_route: dict[str, list[float]] = defaultdict(list)
    failed: Counter[str] = Counter()
    failed_statuses: dict[str, Counter[int]] = defaultdict(Counter)
    for route, status, ms in samples:
        if 0 < status < 500:
            by_route[route].append(ms)
        else:
            failed[route] += 1
            failed_statuses[route][status] += 1
    table = {}
    for route in sorted(set(by_route) | set(failed)):
        ms = np.asarray(by_route.get(route, [np.nan]))
        p50, p95, p99 = np.percentile(ms, [50, 95, 99])
        table[route] = {
            "n": len(by_route.get(route, [])),
            "failed_attempts": failed[route],
            "failed_statuses": {str(k): v for k, v in sorted(failed_statuses[route].items())},
            "p50_ms": round(float(p50), 1),
            "p95_ms": round(float(p95), 1),
            "p99_ms": round(float(p99), 1),
            "max_ms": round(float(np.max(ms)), 1),
        }
    return table


def server_errors(log_path: Path, limit: int = 20) -> list[str]:
    """The first error lines of the server's log (tracebacks and logged errors), for the report."""
    lines = log_path.read_text(errors="replace").splitlines() if log_path.exists() else []
    return [line for line in lines if "ERROR" in line or "Error" in line][:limit]


def server_samples(access_log: Path) -> list[tuple[str, int, float]]:
    """(route, status, ms) from gunicorn's access log: the time spent in the server, without the client's."""
    out = []
    for line in access_log.read_text(errors="replace").splitlines() if access_log.exists() else []:
        m = ACCESS_RE.search(line)
        if m:
            out.append((route_of(m["method"], m["path"]), int(m["status"]), float(m["ms"])))
    return out


def verify(engine: Engine, outcomes: list[Outcome], definition: StudyDefinition) -> dict:
    """From the database: each confirmed answer stored exactly once, answered trials a prefix, balanced lists,
    no participation stuck (all answered but not completed), every reservation released once it expires."""
    n_questions = len(definition.question_ids)
    with Session(engine) as conn:
        study_pk = conn.scalar(select(Study.id).where(Study.is_active))
        rows = conn.execute(
            select(
                Participant.recruitment_id, Trial.trial_index, Rating.position, Rating.question, Rating.rating
            )
            .join(Trial, Rating.trial_pk == Trial.id)
            .join(Participant, Trial.participant_pk == Participant.id)
            .where(Participant.study_pk == study_pk)
        ).all()
        duplicated = conn.execute(
            select(Rating.trial_pk, Rating.position, Rating.question)
            .group_by(Rating.trial_pk, Rating.position, Rating.question)
            .having(func.count() > 1)
        ).all()
        participants = conn.scalars(select(Participant).where(Participant.study_pk == study_pk)).all()
        per_trial = conn.execute(
            select(Trial.participant_pk, Trial.trial_index, Trial.submitted_at, func.count(Rating.id))
            .outerjoin(Rating, Rating.trial_pk == Trial.id)
            .group_by(Trial.id, Trial.participant_pk, Trial.trial_index, Trial.submitted_at)
        ).all()
        export_rows = conn.execute(text("SELECT count(*) FROM ratings_export")).scalar_one()
        balance_rows = conn.execute(
            select(Participant.id, Trial.id, TrialSlot.position, Stimulus.condition)
            .join(Trial, Trial.participant_pk == Participant.id)
            .join(TrialSlot, TrialSlot.trial_pk == Trial.id)
            .join(Stimulus, TrialSlot.stimulus_pk == Stimulus.id)
            .where(Participant.study_pk == study_pk, Participant.status == "completed")
        ).all()
        now = utcnow()
        live = list_fill(conn, study_pk, definition.n_lists, now)
        after_expiry = list_fill(
            conn,
            study_pk,
            definition.n_lists,
            now + timedelta(minutes=definition.reservation_minutes, seconds=1),
        )
    stored = {(r[0], r[1], r[2], r[3]): r[4] for r in rows}
    confirmed = {
        (o.pid, t, p, q): v
        for o in outcomes
        for t, answers in o.confirmed.items()
        for p, group in answers.items()
        for q, v in group.items()
    }
    lost = [k for k, v in confirmed.items() if stored.get(k) != v]
    unconfirmed = [k for k in stored if k not in confirmed]

    by_pk = {p.id: p for p in participants}
    trials: dict[int, list[tuple[int, bool, int]]] = defaultdict(list)
    for participant_pk, trial_index, submitted_at, n in per_trial:
        trials[participant_pk].append((trial_index, submitted_at is not None, n))
    not_prefix, partial_trials, stuck, bad_completed = [], [], [], []
    for pk, rows_ in trials.items():
        rows_.sort()
        answered = [s for _, s, _ in rows_]
        n_answered = sum(answered)
        if answered != [True] * n_answered + [False] * (len(answered) - n_answered):
            not_prefix.append(by_pk[pk].recruitment_id)
        partial_trials += [
            (by_pk[pk].recruitment_id, i)
            for i, s, n in rows_
            if n != (n_questions * len(POSITIONS) if s else 0)
        ]
        if by_pk[pk].status == "active" and n_answered == definition.n_trials:
            stuck.append(by_pk[pk].recruitment_id)
        if by_pk[pk].status == "completed" and (
            n_answered != definition.n_trials or by_pk[pk].completed_at is None
        ):
            bad_completed.append(by_pk[pk].recruitment_id)

    slot_counts: dict[int, Counter] = defaultdict(Counter)
    for participant_pk, _, position, condition in balance_rows:
        slot_counts[participant_pk][(position, condition)] += 1
    per_cell = definition.n_trials // len(definition.conditions)
    unbalanced_orders = [
        by_pk[pk].recruitment_id
        for pk, c in slot_counts.items()
        if sorted(c.values()) != [per_cell] * (len(POSITIONS) * len(definition.conditions))
    ]

    completed_per_list = [0] * definition.n_lists
    for p in by_pk.values():
        if p.status == "completed":
            completed_per_list[p.list_id] += 1
    simulated = {o.pid for o in outcomes}
    in_db = {p.recruitment_id for p in by_pk.values()}
    checks = {
        "every_confirmed_answer_stored_once": not lost and not duplicated,
        "no_partial_trials": not partial_trials,
        "answered_trials_are_a_prefix": not not_prefix,
        "completed_means_all_trials": not bad_completed,
        "no_participation_stuck": not stuck,
        "one_participation_per_recruitment_id": in_db <= simulated and len(by_pk) == len(in_db),
        "lists_balanced_within_one": max(live) - min(live) <= 1,
        "reservations_released_on_expiry": after_expiry == completed_per_list,
        "export_view_has_every_answer": export_rows == len(stored),
        "each_condition_equally_often_per_position": not unbalanced_orders,
    }
    return {
        "passed": all(checks.values()),
        "checks": checks,
        "confirmed_answers": len(confirmed),
        "stored_answers": len(stored),
        "lost": len(lost),
        "duplicated": len(duplicated),
        "stored_unconfirmed": len(unconfirmed),
        "participants_in_db": len(by_pk),
        "live_per_list": live,
        "completed_per_list": completed_per_list,
        "after_expiry_per_list": after_expiry,
        "examples": {
            "lost": [list(k) for k in lost[:5]],
            "partial_trials": [list(k) for k in partial_trials[:5]],
            "not_prefix": not_prefix[:5],
            "stuck": stuck[:5],
            "unbalanced_orders": unbalanced_orders[:5],
        },
    }


# ---------------------------------------------------------------- one run per database


def run_participants(
    base_url: str, config: LoadConfig, definition: StudyDefinition
) -> tuple[list[Outcome], Recorder, float]:
    recorder = Recorder()
    t0 = time.monotonic()
    deadline = t0 + config.max_duration_s
    rng = np.random.default_rng(config.seed)
    delays = rng.uniform(0, config.ramp_s, size=config.participants)
    sims = [
        SimParticipant(i, base_url, config, definition, recorder, deadline)
        for i in range(config.participants)
    ]
    with concurrent.futures.ThreadPoolExecutor(
        max_workers=config.participants, thread_name_prefix="participant"
    ) as pool:
        outcomes = list(pool.map(lambda pair: pair[0].run(pair[1]), zip(sims, delays, strict=True)))
    return outcomes, recorder, time.monotonic() - t0


def run_database(kind: str, config: LoadConfig, stimuli_dir: Path, workdir: Path) -> dict:
    """Serve, load, stop, verify: the result for one database."""
    definition, _ = load_definition(DEFAULT_DEFINITION)
    with database(kind, workdir, pg_admin_url=config.pg_admin_url) as url:
        server = start_server(
            database_url=url,
            stimuli_dir=stimuli_dir,
            workdir=workdir,
            secret_key=secrets.token_hex(32),
            workers=config.workers,
            threads=config.threads,
        )
        try:
            outcomes, recorder, wall_s = run_participants(server.url, config, definition)
        finally:
            server.stop()
        engine = make_engine(url)
        try:
            verification = verify(engine, outcomes, definition)
        finally:
            engine.dispose()
        states = Counter(o.state for o in outcomes)
        client = latency_table(recorder.samples)
        n_requests = len(recorder.samples)
        submit = client.get(SUBMIT_ROUTE, {})
        return {
            "database": kind,
            "wall_s": round(wall_s, 1),
            "requests": n_requests,
            "throughput_rps": round(n_requests / wall_s, 1),
            "submissions_per_s": round(submit.get("n", 0) / wall_s, 2),
            "participants": dict(states),
            "failures": [o.detail for o in outcomes if o.state == "failed"][:10],
            "behaviour": {
                k: sum(getattr(o, k) for o in outcomes)
                for k in ("retries", "duplicates", "double_clicks", "reloads", "second_tabs")
            },
            "client_latency": client,
            "server_latency": latency_table(server_samples(server.access_log)),
            "server_errors": server_errors(server.log_path),
            "submit_p99_ms": submit.get("p99_ms"),
            "submit_p99_target_met": submit.get("p99_ms", np.inf) < config.submit_p99_target_ms,
            "verification": verification,
        }


def print_result(result: dict) -> None:
    print(f"\n== {result['database']}: {result['participants']}  {result['wall_s']} s, "
          f"{result['requests']} requests, {result['throughput_rps']} req/s, "
          f"{result['submissions_per_s']} submissions/s")  # fmt: skip
    print(f"   behaviour: {result['behaviour']}")
    header = " ".join(f"{h:>8s}" for h in ("p50", "p95", "p99", "max"))
    print(f"   {'route':32s} {'n':>6s} {'fail':>5s} {header}  (client ms | server p99 ms)")
    for route, s in result["client_latency"].items():
        server_p99 = result["server_latency"].get(route, {}).get("p99_ms", float("nan"))
        print(f"   {route:32s} {s['n']:6d} {s['failed_attempts']:5d} {s['p50_ms']:8.1f} {s['p95_ms']:8.1f} "
              f"{s['p99_ms']:8.1f} {s['max_ms']:8.1f}  | {server_p99:.1f}")  # fmt: skip
    v = result["verification"]
    print(f"   verification {'PASSED' if v['passed'] else 'FAILED'}: {v['confirmed_answers']} confirmed "
          f"answers, {v['stored_answers']} stored, {v['lost']} lost, {v['duplicated']} duplicated; "
          f"lists live {v['live_per_list']} completed {v['completed_per_list']}")  # fmt: skip
    for name, ok in v["checks"].items():
        if not ok:
            print(f"   FAILED check {name}: {v['examples']}")
    for detail in result["failures"]:
        print(f"   participant failed: {detail}")
    for route, s in result["client_latency"].items():
        if s["failed_attempts"]:
            print(f"   {route}: failed attempts by status (0 = no answer) {s['failed_statuses']}")
    for line in result["server_errors"]:
        print(f"   server: {line}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=LoadConfig.participants)
    parser.add_argument("--db", default=",".join(DATABASES), help="comma-separated: sqlite, postgres")
    parser.add_argument("--workers", type=int, default=LoadConfig.workers)
    parser.add_argument("--threads", type=int, default=LoadConfig.threads)
    parser.add_argument("--think-scale", type=float, default=LoadConfig.think_scale,
                        help="multiplies every think time (0.05 for a quick run)")  # fmt: skip
    parser.add_argument("--ramp-s", type=float, default=LoadConfig.ramp_s)
    parser.add_argument("--max-duration-s", type=float, default=LoadConfig.max_duration_s)
    parser.add_argument("--seed", type=int, default=LoadConfig.seed)
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "out" / "load.json")
    args = parser.parse_args(argv)
    config = LoadConfig(
        participants=args.participants,
        databases=tuple(d.strip() for d in args.db.split(",") if d.strip()),
        workers=args.workers,
        threads=args.threads,
        think_scale=args.think_scale,
        ramp_s=args.ramp_s,
        max_duration_s=args.max_duration_s,
        seed=args.seed,
    )
    print(f"load: {config.participants} participants on {', '.join(config.databases)}; gunicorn "
          f"{config.workers} workers x {config.threads} threads; think scale {config.think_scale}; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    results = []
    with tempfile.TemporaryDirectory(prefix="study-load-") as tmp:
        workdir = Path(tmp)
        stimuli_dir = write_stimuli(workdir / "stimuli").parent
        for kind in config.databases:
            result = run_database(kind, config, stimuli_dir, workdir)
            print_result(result)
            results.append(result)
    report = {
        "config": asdict(config),
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "load_average_1m": os.getloadavg()[0],
        },
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"\nwrote {args.out}")
    if not all(r["verification"]["passed"] and not r["failures"] for r in results):
        return 1
    return 0 if all(r["submit_p99_target_met"] for r in results) else 2


if __name__ == "__main__":
    sys.exit(main())
