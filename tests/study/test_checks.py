"""The spoken checks (study/checks.py, study/flow.py): load-stimuli reads and hash-verifies checks.json
against the definition; an in-trial attention check is scored at its stated tolerance and a failure ends the
participation with the screened-out code; the sound check's number is drawn on the server, reaches the page
only as audio built from the digit clips, and its attempts are limited.
"""

from __future__ import annotations

import io
import json
import shutil
import wave
from pathlib import Path

import numpy as np
import pytest
from studyflow import QUESTIONS, Walker, answers, row_counts

from contracts import CHECKS_NAME, MANIFEST_NAME
from study.db import get_session
from study.definition import DEFAULT_DEFINITION, definition_from_dict
from study.design import POSITIONS
from study.export import export_rows
from study.files import sha256_file
from study.manifest import ManifestError, load_stimuli
from study.models import AttentionResponse
from study.testing import COMPLETION_CODE, SCREENED_OUT_CODE, hidden_fields, make_app, write_stimulus_folder


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    root = tmp_path / "stimuli"
    write_stimulus_folder(root)
    return root


def _checks(folder: Path) -> dict:
    return json.loads((folder / CHECKS_NAME).read_text())


def _load_problems(tmp_path: Path, folder: Path) -> str:
    app = make_app(f"sqlite:///{tmp_path / 'empty.db'}", _empty_folder(tmp_path))
    with app.app_context(), pytest.raises(ManifestError) as info:
        load_stimuli(folder / MANIFEST_NAME, replace=True)
    app.extensions["study_db"].engine.dispose()
    return str(info.value)


def _empty_folder(tmp_path: Path) -> Path:
    """A second study to load first, so that the one under test is loaded with --replace."""
    root = tmp_path / "other"
    if not root.exists():
        write_stimulus_folder(root, study_id="other")
    return root


def test_load_stimuli_needs_checks_json_and_says_how_to_make_it(tmp_path, folder):
    (folder / CHECKS_NAME).unlink()
    message = _load_problems(tmp_path, folder)
    assert (
        f"{folder / CHECKS_NAME}: no such file: the study definition needs the sound check's spoken digits"
        in message
    )
    assert "in-trial checks' clips ['answer-6', 'answer-2']" in message
    assert f"python -m generator spoken-checks -o {folder}" in message


def test_load_stimuli_verifies_every_clip_and_its_fit_to_the_definition(tmp_path, folder):
    doc = _checks(folder)
    digit7_en = next(i for i, c in enumerate(doc["clips"]) if (c["id"], c["language"]) == ("digit-7", "en"))
    (folder / doc["clips"][digit7_en]["path"]).write_bytes(b"RIFF changed")
    answer2_ja = next(i for i, c in enumerate(doc["clips"]) if (c["id"], c["language"]) == ("answer-2", "ja"))
    doc["clips"][answer2_ja]["answer"] = 3  # the clip asks for 3, the definition's TC2 expects 2
    doc["clips"] = [c for c in doc["clips"] if (c["id"], c["language"]) != ("answer-6", "en")]
    (folder / CHECKS_NAME).write_text(json.dumps(doc))
    message = _load_problems(tmp_path, folder)
    src = folder / CHECKS_NAME
    assert (
        f"{DEFAULT_DEFINITION}: attention_checks[1].clip: {src} has no instruction clip 'answer-6' in 'en'"
        in message
    )
    assert (
        f"{DEFAULT_DEFINITION}: attention_checks[2].answer: 2, but clip 'answer-2' in 'ja' asks for 3"
        in message
    )
    assert f"{src}: clips[{digit7_en}].sha256: checks/en/digit-7.wav has sha256 " in message


def test_load_stimuli_refuses_a_clip_that_is_not_16_bit_mono(tmp_path, folder):
    doc = _checks(folder)
    clip = doc["clips"][0]
    path = folder / clip["path"]
    with wave.open(str(path), "wb") as w:
        w.setnchannels(2)
        w.setsampwidth(2)
        w.setframerate(clip["sr"])
        w.writeframes(np.zeros(2 * clip["n_samples"], dtype="<i2").tobytes())
    clip["sha256"] = sha256_file(path)
    (folder / CHECKS_NAME).write_text(json.dumps(doc))
    assert f"clips[0].path: {clip['path']} has 2 channel(s) of 16 bits, expected 1 x 16" in _load_problems(
        tmp_path, folder
    )


def test_changed_checks_under_a_loaded_study_are_refused(tmp_path, folder):
    app = make_app(f"sqlite:///{tmp_path / 'a.db'}", folder)
    doc = _checks(folder)
    doc["created_utc"] = "2027-01-01T00:00:00Z"
    (folder / CHECKS_NAME).write_text(json.dumps(doc))
    with app.app_context(), pytest.raises(ManifestError, match="was loaded with other spoken checks"):
        load_stimuli(folder / MANIFEST_NAME)
    app.extensions["study_db"].engine.dispose()


# ---------------------------------------------------------------- in-trial checks at the tolerance's edges


def _at_check(app, check_id: str = "TC1") -> tuple[Walker, dict]:
    """A participant at the in-trial check's page (after its trials, the page check answered right)."""
    w = Walker(app)
    w.start()
    loc = w.pass_sound_check()
    while not (loc.startswith("/p/trial/") and w.check_of(int(loc.rsplit("/", 1)[1])) == check_id):
        if loc.startswith("/p/check/"):
            loc = w.answer_check(loc.rsplit("/", 1)[1], 2)
            continue
        loc = w.submit(int(loc.rsplit("/", 1)[1]), {"answers": answers(4), "response_time_ms": 1500}).json[
            "next_url"
        ]
    return w, w.open_trial(int(loc.rsplit("/", 1)[1]))


def _post(w: Walker, config: dict, given: dict):
    body = {"answers": given, "response_time_ms": 1500}
    return w.client.post(config["submit_url"], json=body, headers={"X-CSRFToken": config["csrf_token"]})


def test_an_in_trial_check_passes_within_its_tolerance(app):
    w, config = _at_check(app)  # TC1 asks for 6 with tolerance 1 (paper.json)
    assert config["trial_index"] == 15 and "TC1" not in json.dumps(config)  # the page does not say
    edge = {p: {q: (5 if i % 2 else 7) for i, q in enumerate(QUESTIONS)} for p in POSITIONS}
    r = _post(w, config, edge)
    assert r.status_code == 200 and r.json == {"status": "saved", "next_url": "/p/trial/8"}
    p = w.participant()
    assert p.status == "active" and p.failed_attention_checks == 0 and not p.excluded
    with app.app_context():
        row = get_session().query(AttentionResponse).filter_by(check_id="TC1").one()
    assert (row.kind, row.passed, row.expected, row.max_deviation, row.answer) == ("trial", True, 6, 1, None)


def test_an_in_trial_check_one_point_beyond_its_tolerance_fails_and_ends_the_study(app):
    w, config = _at_check(app)
    beyond = answers(6, right={"Q1": 6, "Q2": 4, "Q3": 6})  # one answer 2 points from 6
    r = _post(w, config, beyond)
    assert r.status_code == 200 and r.json == {"status": "saved", "next_url": "/p/end"}
    p = w.participant()
    assert p.status == "screened_out" and p.excluded and p.failed_attention_checks == 1
    end = w.client.get("/p/end")
    assert SCREENED_OUT_CODE in end.text and COMPLETION_CODE not in end.text
    # the check's answers are not ratings: the export holds the 8 rating trials only
    with app.app_context():
        assert {r["trial_index"] for r in export_rows()} == set(range(8))


def test_tolerance_zero_and_two(tmp_path, stimuli_dir):
    raw = json.loads(DEFAULT_DEFINITION.read_text())
    raw["attention_checks"][1]["tolerance"] = 0
    d = definition_from_dict(raw)
    tc1 = d.check("TC1")
    assert tc1.passes([6] * 9) == (True, 0) and tc1.passes([6] * 8 + [5]) == (False, 1)
    raw["attention_checks"][1]["tolerance"] = 2
    tc1 = definition_from_dict(raw).check("TC1")
    assert tc1.passes([4] * 9) == (True, 2) and tc1.passes([4] * 8 + [3]) == (False, 3)


# ---------------------------------------------------------------- the sound check


def _pcm(wav_bytes: bytes) -> np.ndarray:
    with wave.open(io.BytesIO(wav_bytes)) as w:
        return np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")


def test_the_number_is_only_ever_audio_built_from_the_digit_clips(app, stimuli_dir):
    w = Walker(app)
    w.start()
    number = w.participant().sound_check_number
    page = w.client.get("/p/instructions")
    assert number not in hidden_fields(page.text).values() and f">{number}<" not in page.text
    assert 'data-src="/p/sound-check.wav"' in page.text  # one URL for every participant: no number in it
    audio = _pcm(w.client.get("/p/sound-check.wav").data)
    lang = w.participant().language
    digits = [_pcm((stimuli_dir / f"checks/{lang}/digit-{c}.wav").read_bytes()) for c in number]
    # every digit's clip, in order, with silence between: the spoken number
    at = 0
    for clip in digits:
        found = next(
            i for i in range(at, len(audio) - len(clip) + 1) if np.array_equal(audio[i : i + len(clip)], clip)
        )
        assert np.all(audio[at:found] == 0)
        at = found + len(clip)
    assert w.client.get("/p/sound-check.wav").data == w.client.get("/p/sound-check.wav").data


def test_three_wrong_numbers_screen_out_with_the_screened_out_code(app):
    w = Walker(app, PROLIFIC_PID="pid-sound", STUDY_ID="st", SESSION_ID="se")
    w.start()
    seen = set()
    for attempt in range(3):
        number = w.participant().sound_check_number
        seen.add(number)
        wrong = str((int(number) - 100 + 1) % 900 + 100)
        r = w.client.post("/p/instructions", data=w.sound_form(wrong))
        if attempt < 2:
            assert r.status_code == 400 and f"{2 - attempt}" in r.text
            assert w.participant().status == "active"
        else:
            assert r.status_code == 302 and r.headers["Location"] == "/p/end"
    p = w.participant()
    assert (p.status, p.excluded, p.sound_check_attempts) == ("screened_out", True, 3)
    assert p.exclusion_reason == "failed the sound check 3 time(s)"
    assert len(seen) >= 2  # a new number after each wrong answer (900 possible: a repeat is rare, not wrong)
    end = w.client.get("/p/end")
    assert SCREENED_OUT_CODE in end.text and COMPLETION_CODE not in end.text
    for page in ("/p/instructions", "/p/trial/0", "/p/"):
        assert w.client.get(page).headers["Location"] == "/p/end"
    # no fourth attempt
    again = w.client.post("/p/instructions", data={"csrf_token": w.token(), "attempt": "3", "number": "123"})
    assert again.status_code == 409
    assert w.participant().sound_check_attempts == 3


def test_a_malformed_number_costs_no_attempt(app):
    w = Walker(app)
    w.start()
    for typed in ("12", "1234", "abc", ""):
        r = w.client.post("/p/instructions", data=w.sound_form(typed))
        assert r.status_code == 400 and w.participant().sound_check_attempts == 0, typed
    assert w.pass_sound_check() == "/p/trial/0"


def test_a_folder_without_an_in_trial_check_needs_only_the_digits(tmp_path):
    root = tmp_path / "s"
    write_stimulus_folder(root)
    shutil.rmtree(root / "checks" / "en")
    raw = json.loads(DEFAULT_DEFINITION.read_text())
    raw["languages"], raw["language"], raw["default_language"] = ["ja"], "ja", "ja"
    raw["attention_checks"] = raw["attention_checks"][:1]
    doc = _checks(root)
    doc["clips"] = [c for c in doc["clips"] if c["language"] == "ja" and c["kind"] == "digit"]
    (root / CHECKS_NAME).write_text(json.dumps(doc))
    definition = tmp_path / "ja.json"
    definition.write_text(json.dumps(raw))
    app = make_app(f"sqlite:///{tmp_path / 'ja.db'}", root, DEFINITION=str(definition))
    w = Walker(app)
    assert w.complete() == "/p/end"
    assert row_counts(app)["submitted"] == 15
    app.extensions["study_db"].engine.dispose()
