"""A participant driven through the study app with Flask's test client, for the study tests: consent, the
spoken sound check (its number read from the database, as a participant hears it), trial pages listened to the
end on the app's OffsetClock (no sleeping: the clock is advanced by the clip's length between play and end),
instructed-answer pages and in-trial checks.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from sqlalchemy import func, select

from study.db import get_session
from study.definition import load_definition
from study.design import POSITIONS
from study.models import AttentionResponse, Event, Participant, Rating, Trial
from study.testing import csrf_from, hidden_fields, instructed_answers, trial_config_from, wav_duration_s

META_CSRF_RE = re.compile(r'<meta name="csrf-token" content="([^"]+)"')
DEFINITION = load_definition()[0]  # the paper definition, which the fixture study runs under
QUESTIONS = DEFINITION.question_ids
RIGHT_ANSWERS = {c.id: c.answer for c in DEFINITION.attention_checks}
LISTEN_MARGIN_S = 0.05  # the clock passes the clip's length and a little more between play and end


def answers(value: int = 4, **override: dict[str, int]) -> dict[str, dict[str, int]]:
    """A full set of 9 answers, all `value` unless a position is overridden."""
    out = {p: {q: value for q in QUESTIONS} for p in POSITIONS}
    out.update(override)
    return out


def row_counts(app) -> dict[str, int]:
    """How many rows the tables a participant writes hold, and how many trials are submitted."""
    with app.app_context():
        s = get_session()
        return {
            "participants": s.scalar(select(func.count()).select_from(Participant)),
            "ratings": s.scalar(select(func.count()).select_from(Rating)),
            "submitted": s.scalar(
                select(func.count()).select_from(Trial).where(Trial.submitted_at.is_not(None))
            ),
            "attention": s.scalar(select(func.count()).select_from(AttentionResponse)),
            "events": s.scalar(select(func.count()).select_from(Event)),
        }


class Walker:
    """One participant's browser: a test client with its own cookie jar."""

    def __init__(self, app, **params: str) -> None:
        self.app = app
        self.client = app.test_client()
        self.params = params
        self._token: tuple[str | None, str] | None = None  # (the session's raw token, its signed form)
        self.listened: set[int] = set()  # trial pages this walker played to the end

    @property
    def clock(self):
        return self.app.config["CLOCK"]

    def start(self, *, width: int = 1280, height: int = 800) -> str:
        """Entry + consent; returns where the app redirects."""
        r = self.consent(width=width, height=height)
        assert r.status_code == 302, r.text
        return r.headers["Location"]

    def consent_form(self, *, width: int = 1280, height: int = 800) -> dict[str, object]:
        """The entry page's consent form as a browser would send it (its hidden fields, the box ticked)."""
        page = self.client.get("/", query_string=self.params)
        assert page.status_code == 200, page.text
        return hidden_fields(page.text) | {"consent": "yes", "screen_width": width, "screen_height": height}

    def consent(self, form: dict[str, object] | None = None, **size: int):
        return self.client.post("/consent", data=form if form is not None else self.consent_form(**size))

    def public_id(self) -> str:
        with self.client.session_transaction() as sess:
            return sess["participant"]

    def participant(self) -> Participant:
        with self.app.app_context():
            return (
                get_session()
                .scalars(select(Participant).where(Participant.public_id == self.public_id()))
                .one()
            )

    def sound_form(self, number: str | None = None) -> dict[str, str]:
        """The sound check's form with `number` (default: the one the clip speaks)."""
        page = self.client.get("/p/instructions")
        assert page.status_code == 200, (page.status_code, page.headers.get("Location"))
        number = self.participant().sound_check_number if number is None else number
        return hidden_fields(page.text) | {"number": number}

    def pass_sound_check(self, *, listen: bool = True) -> str:
        """The sound check answered right; with `listen`, the first trial page is then opened and played to
        the end, as a participant arriving there does."""
        r = self.client.post("/p/instructions", data=self.sound_form())
        assert r.status_code == 302, r.text
        if listen:
            self._arrive(r.headers["Location"])
        return r.headers["Location"]

    def _arrive(self, location: str) -> None:
        """On reaching a trial page (not yet played by this walker): open it and play it to the end."""
        if location.startswith("/p/trial/"):
            index = int(location.rsplit("/", 1)[1])
            if index not in self.listened:
                self.open_trial(index)

    def open_trial(self, index: int, *, listen: bool = True) -> dict:
        """The trial page's config; with `listen`, its clip played to the end as the page does it (once: a
        page this walker already played is not played again; `listen(config)` does that)."""
        r = self.client.get(f"/p/trial/{index}")
        assert r.status_code == 200, (r.status_code, r.headers.get("Location"))
        config = trial_config_from(r.text)
        if listen and index not in self.listened:
            self.listen(config)
        return config

    def listen(self, config: dict, *, played_s: float | None = None) -> None:
        """Log play, let `played_s` (default: the clip's length, from its WAV) pass on the app's clock, log
        the end of the audio."""
        duration_s = wav_duration_s(self.client.get(config["audio_url"]).data)
        elapsed_s = duration_s + LISTEN_MARGIN_S if played_s is None else played_s
        headers = {"X-CSRFToken": config["csrf_token"]}
        play = {"events": [{"type": "play", "t_client_ms": 10.0, "audio_time_s": 0.0}]}
        assert self.client.post(config["events_url"], json=play, headers=headers).status_code == 204
        self.clock.advance(elapsed_s)
        end = {"type": "ended", "t_client_ms": 10.0 + 1000 * elapsed_s, "audio_time_s": duration_s}
        assert (
            self.client.post(config["events_url"], json={"events": [end]}, headers=headers).status_code == 204
        )
        self.listened.add(config["trial_index"])

    def token(self) -> str:
        """The session's CSRF token, as every page carries it in <meta name="csrf-token">; read once, since it
        stays valid for the whole session."""
        with self.client.session_transaction() as sess:
            raw = sess.get("csrf_token")
        if self._token is None or self._token[0] != raw:
            page = self.client.get("/p/", follow_redirects=True)
            match = META_CSRF_RE.search(page.text)
            assert match, page.text
            with self.client.session_transaction() as sess:
                self._token = (sess.get("csrf_token"), match.group(1))
        return self._token[1]

    def submit(self, index: int, body: object, *, token: str | None = "session", listen: bool = True):
        """POST a trial's answers; token="session" fetches the valid token, None sends none. With `listen`, a
        trial page this walker has not played yet is opened and played to the end first (when it is the
        current page), and after a save the next trial page is, as a participant does."""
        if listen and index not in self.listened and self._current_trial() == index:
            self.open_trial(index)
        if token == "session":
            token = self.token()
        headers = {"X-CSRFToken": token} if token else {}
        r = self.client.post(f"/p/trial/{index}", json=body, headers=headers)
        if listen and r.status_code == 200:
            self._arrive(r.json["next_url"])
        return r

    def _current_trial(self) -> int | None:
        loc = self.client.get("/p/").headers.get("Location", "")
        return int(loc.rsplit("/", 1)[1]) if loc.startswith("/p/trial/") else None

    def check_of(self, index: int) -> str | None:
        """The in-trial check a trial page carries (read from the database: the page does not say)."""
        with self.app.app_context():
            return (
                get_session()
                .scalars(
                    select(Trial.check_id)
                    .join(Participant)
                    .where(Participant.public_id == self.public_id(), Trial.trial_index == index)
                )
                .one()
            )

    def answer_check(self, check_id: str, answer: int) -> str:
        page = self.client.get(f"/p/check/{check_id}")
        assert page.status_code == 200, page.status_code
        r = self.client.post(
            f"/p/check/{check_id}", data={"csrf_token": csrf_from(page.text), "answer": str(answer)}
        )
        assert r.status_code == 302, r.text
        return r.headers["Location"]

    def complete(
        self,
        *,
        rating: int = 4,
        checks: dict[str, int] | None = None,
        answers_for: Callable[[int], dict] | None = None,
    ) -> str:
        """Walk every step to the end page (or to where a failed check ends it early); `checks` gives the
        answers of the attention checks, page or in-trial (default: the right ones);
        `answers_for(trial_index)` a rating trial's 9 answers (default: all `rating`)."""
        checks = RIGHT_ANSWERS | (checks or {})
        loc = self.start() if "participant" not in self._session() else "/p/"
        for _ in range(100):
            if loc == "/p/":
                loc = self.client.get("/p/").headers["Location"]
            elif loc == "/p/instructions":
                loc = self.pass_sound_check()
            elif loc.startswith("/p/trial/"):
                index = int(loc.rsplit("/", 1)[1])
                config = self.open_trial(index)
                check_id = self.check_of(index)
                if check_id is not None:
                    given = instructed_answers(checks[check_id], QUESTIONS, POSITIONS)
                else:
                    given = answers_for(index) if answers_for else answers(rating)
                r = self.client.post(
                    config["submit_url"],
                    json={"answers": given, "response_time_ms": 2500},
                    headers={"X-CSRFToken": config["csrf_token"]},
                )
                assert r.status_code == 200, r.text
                loc = r.json["next_url"]
            elif loc.startswith("/p/check/"):
                check_id = loc.rsplit("/", 1)[1]
                loc = self.answer_check(check_id, checks[check_id])
            elif loc == "/p/end":
                return loc
            else:
                raise AssertionError(f"unexpected step {loc}")
        raise AssertionError("the flow did not reach the end page")

    def _session(self) -> dict:
        with self.client.session_transaction() as sess:
            return dict(sess)
