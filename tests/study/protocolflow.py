"""Participants of the slider and pairwise protocols (and the side-by-side one with 2 or 4 figures) driven
through the study app with Flask's test client, for the study tests: a study of a shipped or custom definition
made active, every page listened to as its page would (each slot of a slider page on its own, on the app's
OffsetClock), sliders set as they move, HEMVIP check slots answered as their voice asks, pages submitted.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

from sqlalchemy import select
from studyflow import LISTEN_MARGIN_S, Walker

from study.active import ActiveStudy, active_study
from study.db import get_session
from study.definition import DEFAULT_DEFINITION, StudyDefinition
from study.manifest import load_stimuli
from study.models import Participant, Trial, TrialSlot
from study.testing import SYSTEMS_CONDITIONS, trial_config_from, wav_duration_s, write_stimulus_folder

DEFINITIONS = DEFAULT_DEFINITION.parent
FRAMES_RE = re.compile(r"Frames:\s*(\d+)\s*\nFrame Time:\s*([0-9.]+)")


def definition_file(tmp_path: Path, name: str, change: Callable[[dict], None] | None = None) -> Path:
    """A shipped definition (study/definitions/NAME.json), optionally changed, written under tmp_path."""
    raw = json.loads((DEFINITIONS / f"{name}.json").read_text(encoding="utf-8"))
    if change is not None:
        change(raw)
    path = tmp_path / f"{name}-{len(list(tmp_path.glob('*.json')))}.json"
    path.write_text(json.dumps(raw, ensure_ascii=False), encoding="utf-8")
    return path


def systems_folder(root: Path, study_id: str) -> Path:
    """A fixture stimulus folder of the five conditions the demo's systems set has (study.testing)."""
    return write_stimulus_folder(root, study_id=study_id, conditions=SYSTEMS_CONDITIONS)


def activate(app, manifest: Path, definition: Path) -> ActiveStudy:
    """Load `manifest` under `definition` into `app`'s database (SQLite or PostgreSQL) as the active study."""
    with app.app_context():
        load_stimuli(manifest, definition_path=definition, replace=True)
        return active_study()


def motion_duration_s(bvh: str) -> float:
    """A BVH's length as the player finds it: (frames - 1) x frame time."""
    match = FRAMES_RE.search(bvh)
    assert match, "not a BVH"
    return (int(match.group(1)) - 1) * float(match.group(2))


class ProtocolWalker(Walker):
    """A participant of any protocol: Walker's consent and sound check, then its pages by their config."""

    @property
    def definition(self) -> StudyDefinition:
        with self.app.app_context():
            return active_study().definition

    def page(self, index: int) -> dict:
        r = self.client.get(f"/p/trial/{index}")
        assert r.status_code == 200, (r.status_code, r.headers.get("Location"))
        return trial_config_from(r.text)

    def events(self, config: dict, *events: dict) -> int:
        r = self.client.post(
            config["events_url"], json={"events": list(events)}, headers={"X-CSRFToken": config["csrf_token"]}
        )
        return r.status_code

    def slot_duration_s(self, slot: dict) -> float:
        """What a slider slot plays: its own audio's length, else its motion's (or video's, by its header)."""
        if slot["audio_url"]:
            return wav_duration_s(self.client.get(slot["audio_url"]).data)
        return motion_duration_s(self.client.get(slot["motion_url"]).text)

    def play(self, config: dict, slot: dict | None = None, *, played_s: float | None = None) -> None:
        """Play the page (slot None) or one slider slot: play, the clock advanced, ended."""
        if slot is None:
            duration_s = wav_duration_s(self.client.get(config["audio_url"]).data)
        else:
            duration_s = self.slot_duration_s(slot)
        elapsed_s = duration_s + LISTEN_MARGIN_S if played_s is None else played_s
        extra = {} if slot is None else {"slot": slot["slot"]}
        assert self.events(config, {"type": "play", "t_client_ms": 5.0, "audio_time_s": 0.0, **extra}) == 204
        self.clock.advance(elapsed_s)
        end = {"type": "ended", "t_client_ms": 5.0 + 1000 * elapsed_s, "audio_time_s": duration_s, **extra}
        assert self.events(config, end) == 204

    def set_slider(self, config: dict, slot: str, value: object):
        return self.client.post(
            config["value_url"],
            json={"slot": slot, "value": value},
            headers={"X-CSRFToken": config["csrf_token"]},
        )

    def submit_page(self, config: dict, answers: dict, response_time_ms: float = 2500):
        return self.client.post(
            config["submit_url"],
            json={"answers": answers, "response_time_ms": response_time_ms},
            headers={"X-CSRFToken": config["csrf_token"]},
        )

    def check_slots(self, index: int) -> dict[str, str]:
        """The check slots of a page by position -> check id (from the database: the page does not say)."""
        with self.app.app_context():
            rows = get_session().execute(
                select(TrialSlot.position, TrialSlot.check_id)
                .join(Trial)
                .join(Participant)
                .where(
                    Participant.public_id == self.public_id(),
                    Trial.trial_index == index,
                    TrialSlot.check_id.is_not(None),
                )
            )
            return dict(rows.all())

    def answers(self, config: dict, value_for: Callable[[dict, str], int], checks: dict[str, int]) -> dict:
        """The answers of a page: each slot's or question's value_for(config, key); a check slot's from
        `checks`."""
        if config["protocol"] == "sliders":
            instructed = {pos: checks[c] for pos, c in self.check_slots(config["trial_index"]).items()}
            return {
                s["slot"]: instructed.get(s["slot"], value_for(config, s["slot"])) for s in config["slots"]
            }
        if config["protocol"] == "pairwise":
            return {q["id"]: value_for(config, q["id"]) for q in config["questions"]}
        check = self.check_of(config["trial_index"])  # a side-by-side in-trial check: its voice's answer
        return {
            p: {q["id"]: checks[check] if check else value_for(config, p) for q in config["questions"]}
            for p in config["positions"]
        }

    def complete(
        self,
        *,
        value_for: Callable[[dict, str], int] = lambda config, key: config["scale"]["max"],
        checks: dict[str, int] | None = None,
    ) -> str:
        """Walk every step to the end page (or to where a failed check ends it early); sliders set one by one
        through the value route before the page is submitted. `checks` overrides the attention checks'
        answers (default: the instructed ones)."""
        d = self.definition
        instructed = {c.id: c.answer for c in d.attention_checks} | (checks or {})
        loc = self.start()
        for _ in range(200):
            if loc == "/p/":
                loc = self.client.get("/p/").headers["Location"]
            elif loc == "/p/instructions":
                loc = self.pass_sound_check(listen=False)
            elif loc.startswith("/p/trial/"):
                config = self.page(int(loc.rsplit("/", 1)[1]))
                given = self.answers(config, value_for, instructed)
                if config["protocol"] == "sliders":
                    for slot in config["slots"]:
                        self.play(config, slot)
                        assert self.set_slider(config, slot["slot"], given[slot["slot"]]).status_code == 200
                else:
                    self.play(config)
                r = self.submit_page(config, given)
                assert r.status_code == 200, r.text
                loc = r.json["next_url"]
            elif loc.startswith("/p/check/"):
                check_id = loc.rsplit("/", 1)[1]
                loc = self.answer_check(check_id, instructed[check_id])
            elif loc == "/p/end":
                return loc
            else:
                raise AssertionError(f"unexpected step {loc}")
        raise AssertionError("the flow did not reach the end page")
