"""A participant driven through the study app with Flask's test client, for the study tests."""

from __future__ import annotations

import re
from collections.abc import Callable

from sqlalchemy import func, select

from study.db import get_session
from study.definition import load_definition
from study.design import POSITIONS
from study.models import AttentionResponse, Event, Participant, Rating, Trial
from study.testing import csrf_from, trial_config_from

META_CSRF_RE = re.compile(r'<meta name="csrf-token" content="([^"]+)"')
QUESTIONS = load_definition()[0].question_ids  # the paper definition's, which the fixture study runs under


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

    def start(self, *, width: int = 1280, height: int = 800) -> str:
        """Entry + consent; returns where the app redirects."""
        page = self.client.get("/", query_string=self.params)
        assert page.status_code == 200, page.text
        r = self.client.post(
            "/consent",
            data={
                "csrf_token": csrf_from(page.text),
                "consent": "yes",
                "screen_width": width,
                "screen_height": height,
            }
            | self.params,
        )
        assert r.status_code == 302, r.text
        return r.headers["Location"]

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

    def pass_sound_check(self) -> str:
        page = self.client.get("/p/instructions")
        beeps = self.participant().sound_check_beeps
        r = self.client.post(
            "/p/instructions", data={"csrf_token": csrf_from(page.text), "beeps": str(beeps)}
        )
        assert r.status_code == 302, r.text
        return r.headers["Location"]

    def open_trial(self, index: int) -> dict:
        r = self.client.get(f"/p/trial/{index}")
        assert r.status_code == 200, (r.status_code, r.headers.get("Location"))
        return trial_config_from(r.text)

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

    def submit(self, index: int, body: object, *, token: str | None = "session"):
        """POST a trial's answers; token="session" fetches the valid token, None sends none."""
        if token == "session":
            token = self.token()
        headers = {"X-CSRFToken": token} if token else {}
        return self.client.post(f"/p/trial/{index}", json=body, headers=headers)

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
        """Walk every step to the end page; `checks` gives the attention-check answers (default: right);
        `answers_for(trial_index)` the trial's 9 answers (default: all `rating`)."""
        checks = checks if checks is not None else {"AC1": 2, "AC2": 6}
        loc = self.start() if "participant" not in self._session() else "/p/"
        for _ in range(100):
            if loc == "/p/":
                loc = self.client.get("/p/").headers["Location"]
            elif loc == "/p/instructions":
                loc = self.pass_sound_check()
            elif loc.startswith("/p/trial/"):
                index = int(loc.rsplit("/", 1)[1])
                config = self.open_trial(index)
                r = self.client.post(
                    config["submit_url"],
                    json={
                        "answers": answers_for(index) if answers_for else answers(rating),
                        "response_time_ms": 2500,
                    },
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
