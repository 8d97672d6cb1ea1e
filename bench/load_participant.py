"""One simulated participant of the load bench: a browser's cookie jar walking the whole study flow (the
spoken sound check, every trial page played for its clip's real length, the in-trial and page attention
checks answered as instructed, the end page's completion code) with think times, retries with backoff,
double clicks, resubmissions, reloads, a second tab or abandoning; every confirmed answer recorded for the
check from the database (bench/load_check.py).
"""

from __future__ import annotations

import concurrent.futures
import re
import secrets
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import requests

from bench.load_config import LoadConfig, LoadError
from bench.load_hearing import Hearing
from study.definition import StudyDefinition
from study.design import POSITIONS
from study.testing import (
    csrf_from,
    hidden_fields,
    instructed_answers,
    trial_config_from,
    wav_duration_s,
)

ROUTES = (  # (pattern, template); the first match names a request in the report
    (re.compile(r"^/$"), "/"),
    (re.compile(r"^/p/trial/\d+/events$"), "/p/trial/<i>/events"),
    (re.compile(r"^/p/trial/\d+$"), "/p/trial/<i>"),
    (re.compile(r"^/p/check/[^/]+$"), "/p/check/<id>"),
    (re.compile(r"^/m/[^/]+$"), "/m/<token>"),
)
SCREEN_PX = (1280, 800)


def route_of(method: str, path: str) -> str:
    path = path.split("?", 1)[0]
    for pattern, template in ROUTES:
        if pattern.match(path):
            return f"{method} {template}"
    return f"{method} {path}"


@dataclass(frozen=True)
class HeardAudio:
    """A trial page's audio as the participant heard it: its length, and the answer it asks for when it is an
    in-trial check's instruction (None for an utterance)."""

    duration_s: float
    instructed: int | None


@dataclass
class Recorder:
    """Every attempt's (route, status, ms), status 0 being a connection error or a timeout; and how many
    answers the participants have had confirmed, which a caller can wait on."""

    samples: list[tuple[str, int, float]] = field(default_factory=list)
    n_confirmed: int = 0
    changed: threading.Condition = field(default_factory=threading.Condition)

    def add(self, route: str, status: int, ms: float) -> None:
        with self.changed:
            self.samples.append((route, status, ms))

    def confirm(self) -> None:
        with self.changed:
            self.n_confirmed += 1
            self.changed.notify_all()

    def wait_confirmed(self, n: int, timeout_s: float) -> bool:
        """Until at least `n` trials are confirmed in all (True), or `timeout_s` passed (False)."""
        with self.changed:
            return self.changed.wait_for(lambda: self.n_confirmed >= n, timeout=timeout_s)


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
        hearing: Hearing,
        recorder: Recorder,
        deadline: float,
    ) -> None:
        self.base, self.config, self.definition, self.hearing = base_url, config, definition, hearing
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
        self.heard: dict[str, HeardAudio] = {}  # what the audio of those URLs holds
        # attempts of this thread's latest request (a double click sends from two threads): > 1 when an
        # earlier attempt may have been stored
        self._attempts = threading.local()

    # -- plumbing

    @property
    def last_attempts(self) -> int:
        return getattr(self._attempts, "n", 0)

    def think(self, seconds: float) -> None:
        time.sleep(seconds * self.config.think_scale)

    def rate(self, seconds: float) -> None:
        """The time spent on the answers, never under what the server accepts as a response time."""
        time.sleep(max(seconds * self.config.think_scale, self.config.min_rating_s))

    def request(
        self, method: str, path: str, *, expect: tuple[int, ...], http: requests.Session | None = None, **kw
    ) -> requests.Response:
        """One request as a browser page would retry it: connection errors and 5xx again with backoff."""
        http = http or self.http
        route = route_of(method, path)
        for attempt in range(self.config.max_retries + 1):
            self._attempts.n = attempt + 1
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
                    code = self.config.completion_code
                    if code not in page.text:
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
            "csrf_token": csrf_from(page.text),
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
        """The number the clip speaks, typed into the form with its hidden fields (csrf_token, attempt: a
        retried form is then answered as its first attempt was)."""
        page = self.request("GET", "/p/instructions", expect=(200,))
        form = hidden_fields(page.text)
        number = self.hearing.number(self.request("GET", "/p/sound-check.wav", expect=(200,)).content)
        self.think(self.config.instructions_think_s)
        r = self.request("POST", "/p/instructions", expect=(302,), data=form | {"number": number})
        return self.follow(r.headers["Location"])

    def fetch_media(self, urls: list[str]) -> None:
        for url in urls:
            if url not in self.fetched:
                self.request("GET", url, expect=(200,))
                self.fetched.add(url)

    def audio(self, url: str) -> HeardAudio:
        """A trial page's audio, loaded once (the browser's cache keeps it)."""
        if url not in self.heard:
            data = self.request("GET", url, expect=(200,)).content
            self.heard[url] = HeardAudio(wav_duration_s(data), self.hearing.instructed_answer(data))
            self.fetched.add(url)
        return self.heard[url]

    def open_trial(self, index: int) -> dict:
        page = self.request("GET", f"/p/trial/{index}", expect=(200, 302))
        if page.status_code == 302:
            raise LoadError(f"trial {index} redirected to {page.headers['Location']} instead of showing")
        return trial_config_from(page.text)

    def events(self, config: dict, kinds: list[str], audio_time_s: float) -> None:
        """Log playback events, each as it happens (the server's receive times are what it measures)."""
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

    def listen(self, config: dict, duration_s: float, start: str = "play") -> float:
        """A playback to the end in real time, as the page logs it; returns when the server confirmed the
        end (time.monotonic()). The response time counts from there: counted from the page's own end, an
        end event held up by retries would claim more time than the server has seen since it."""
        self.events(config, [start], 0.0)
        time.sleep(duration_s)
        self.events(config, ["ended"], duration_s)
        return time.monotonic()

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
            self.heard.clear()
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
        heard = self.audio(config["audio_url"])
        self.fetch_media(config["motion_urls"])
        if config["prefetch"]:
            self.audio(config["prefetch"]["audio_url"])
            self.fetch_media(config["prefetch"]["motion_urls"])
        if self.abandon_at == index:
            return None
        is_check = index >= self.definition.n_trials  # an in-trial check's page: n_trials + k
        if is_check != (heard.instructed is not None):
            what = "an in-trial check's instruction" if heard.instructed is not None else "an utterance"
            raise LoadError(f"trial page {index} of {self.definition.n_trials} rating trials plays {what}")
        ended_at = self.listen(config, heard.duration_s)
        if self.rng.random() < self.config.replay_p:
            self.listen(config, heard.duration_s, "replay")  # the response time counts from the first end
        rating_s = float(self.rng.uniform(*self.config.rating_think_s))
        self.rate(rating_s)
        if self.rng.random() < self.config.reload_p:
            resumed = self.follow(self.request("GET", "/p/", expect=(302,)).headers["Location"])
            if resumed != f"/p/trial/{index}":
                raise LoadError(f"a reload of trial {index} resumed at {resumed}")
            # a new page, which has the clip heard to the end again before it takes the answers
            config = self.open_trial(index)
            ended_at = self.listen(config, heard.duration_s)
            self.rate(rating_s)
            self.outcome.reloads += 1
        if is_check:
            answers = instructed_answers(heard.instructed, self.definition.question_ids, POSITIONS)
        else:
            answers = {
                p: {q: int(self.rng.integers(1, 8)) for q in self.definition.question_ids} for p in POSITIONS
            }
        body = {"answers": answers, "response_time_ms": round((time.monotonic() - ended_at) * 1000)}
        if self.rng.random() < self.config.double_click_p:
            reply = self.double_click(config, body)
        else:
            reply = self.submit(config, body)
            if reply["status"] != "saved" and not (reply["status"] == "already_saved" and reply["retried"]):
                raise LoadError(f"trial {index}: first submission answered {reply['status']!r}")
        self.outcome.confirmed[index] = answers
        self.recorder.confirm()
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
            data={"csrf_token": csrf_from(page.text), "answer": answer},
        )
        if r.status_code == 409:
            if self.last_attempts == 1:
                raise LoadError(f"attention check {check_id}: 409 at the first attempt: {r.text[:200]!r}")
            return "/p/"  # an earlier attempt was stored: resume from the server's state
        return self.follow(r.headers["Location"])
