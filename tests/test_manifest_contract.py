"""The manifest's version 2 (contracts/manifest.py, docs/manifest.md): any number of conditions with their
roles, motion and video stimuli, and version 1 still read (upgraded in memory); the rating clips of
checks.json (contracts/checks.py). Plain dicts: the contract reads no file.
"""

from __future__ import annotations

import copy

import pytest
from manifest_builder import v1_manifest, v2_manifest

import contracts

FIVE = (
    ("original", "natural"),
    ("predicted", "system"),
    ("mismatched", "mismatched"),
    ("rnn", "system"),
    ("untrained", "system"),
)


def _problems(m: dict) -> list[str]:
    return contracts.manifest_problems(m, source="m.json")


def test_any_number_of_conditions_with_their_roles():
    for conditions in (FIVE, FIVE[:2], (*FIVE, *((f"s{i}", "system") for i in range(7)))):
        m = v2_manifest(3, conditions)
        assert _problems(m) == [], conditions
        assert contracts.condition_roles(m) == dict(conditions)
        assert contracts.check_manifest(m) is m
    # two natural conditions (two takes, say) and no mismatched one are the writer's business
    assert _problems(v2_manifest(2, (("take1", "natural"), ("take2", "natural")))) == []


def test_the_donor_rule_follows_the_role_not_the_name():
    m = v2_manifest(3, (("N", "natural"), ("anchor", "mismatched"), ("sys", "system")))
    assert _problems(m) == []
    anchor = next(i for i, s in enumerate(m["stimuli"]) if s["condition"] == "anchor")
    bad = copy.deepcopy(m)
    bad["stimuli"][anchor]["donor"] = None
    assert any(
        p.startswith(f"m.json: stimuli[{anchor}].donor: a mismatched stimulus needs a donor")
        for p in _problems(bad)
    )
    bad["stimuli"][anchor]["donor"] = bad["stimuli"][anchor]["utterance"]
    assert any("needs a donor other than 'utt_0000'" in p for p in _problems(bad))
    system = next(i for i, s in enumerate(m["stimuli"]) if s["condition"] == "sys")
    bad = copy.deepcopy(m)
    bad["stimuli"][system]["donor"] = "utt_0002"
    assert (
        f"m.json: stimuli[{system}].donor: only mismatched stimuli have a donor ('sys' is a system "
        "condition), got 'utt_0002'" in _problems(bad)
    )


def test_a_condition_without_its_stimuli_and_an_unlisted_one_are_named():
    m = v2_manifest(2, FIVE)
    m["conditions"] = m["conditions"][:4]  # untrained no longer listed, its stimuli still there
    problems = _problems(m)
    assert any(
        p.startswith("m.json: stimuli[4].condition: 'untrained' is not one of ['original',") for p in problems
    )
    m = v2_manifest(2, FIVE)
    m["stimuli"] = [s for s in m["stimuli"] if s["id"] != "utt_0001/rnn"]
    assert "m.json: stimuli: no stimulus for ['utt_0001/rnn']" in _problems(m)


def test_video_stimuli():
    m = v2_manifest(3, FIVE, kind="video")
    assert _problems(m) == []
    mp4 = copy.deepcopy(m)
    for stim in mp4["stimuli"]:
        stim |= {
            "container": "mp4",
            "video_codec": "h264",
            "audio_codec": "aac",
            "path": stim["path"][:-4] + "mp4",
        }
    assert _problems(mp4) == []
    # a video has its own frame rate: 25 fps in a set whose motion rate is 30
    own = copy.deepcopy(m)
    stim = own["stimuli"][0]
    stim |= {
        "fps": 25.0,
        "n_frames": round(stim["duration_s"] * 25),
        "duration_s": round(stim["duration_s"] * 25) / 25,
    }
    assert _problems(own) == []


VIDEO_BREAKS = {  # change to stimuli[0] of a video set -> the message after "m.json: stimuli[0]"
    "codecs of another container": (
        {"video_codec": "h264"},
        ": a webm video holds vp9 + opus, got video_codec 'h264' and audio_codec 'opus'",
    ),
    "unknown codec": ({"audio_codec": "mp3"}, ".audio_codec: must be one of ['aac', 'opus'], got 'mp3'"),
    "unknown container": ({"container": "avi"}, ".container: must be one of ['mp4', 'webm'], got 'avi'"),
    "name of another container": (
        {"path": "video/utt_0000/original.mp4"},
        ".path: a webm video's name ends in .webm",
    ),
    "missing size": ({"width": None}, ".width: expected int, got null"),
    "tiny": ({"height": 8}, ".height: must be >= 16, got 8"),
    "no frames": ({"n_frames": 0, "duration_s": 0.0}, ".n_frames: must be >= 1, got 0"),
    "duration not n_frames / fps": ({"duration_s": 1.0}, ".duration_s: is 1.0, but n_frames / fps = 2.0000"),
    "a frame too long": (
        {"n_frames": 62, "duration_s": 62 / 30},
        ".duration_s: the video lasts 2.0667 s, its audio 2.0000 s: more than one frame apart",
    ),
}


@pytest.mark.parametrize("change, message", VIDEO_BREAKS.values(), ids=VIDEO_BREAKS.keys())
def test_each_video_rule_names_the_field(change, message):
    m = v2_manifest(2, kind="video")
    m["stimuli"][0].update(change)
    problems = _problems(m)
    assert any(p.startswith(f"m.json: stimuli[0]{message}") for p in problems), problems


def test_a_video_missing_its_video_keys_names_each():
    m = v2_manifest(2, kind="video")
    for key in ("container", "width"):
        del m["stimuli"][1][key]
    problems = _problems(m)
    assert "m.json: stimuli[1].container: is missing" in problems
    assert "m.json: stimuli[1].width: is missing" in problems


def test_a_mix_of_kinds_is_the_contracts_and_the_readers_business():
    m = v2_manifest(2, FIVE)
    video = v2_manifest(2, FIVE, kind="video")
    # the rnn condition delivered as video, the rest as motion
    m["stimuli"] = [
        v if v["condition"] == "rnn" else s for s, v in zip(m["stimuli"], video["stimuli"], strict=True)
    ]
    assert _problems(m) == []


# ---------------------------------------------------------------------------------------- version 1


def test_version_1_still_loads_upgraded_in_memory():
    old = v1_manifest(4)
    frozen = copy.deepcopy(old)
    assert _problems(old) == []
    upgraded = contracts.check_manifest(old)
    assert old == frozen  # the document itself is not changed
    assert upgraded["schema_version"] == 2 and _problems(upgraded) == []
    assert upgraded["conditions"] == [
        {"name": "original", "role": "natural", "origin": {"type": "recording"}},
        {
            "name": "predicted",
            "role": "system",
            "origin": {"type": "checkpoint", "checkpoint_sha256": "0" * 64},
        },
        {"name": "mismatched", "role": "mismatched", "origin": {"type": "recording"}},
    ]
    assert {s["kind"] for s in upgraded["stimuli"]} == {"motion"}
    assert contracts.condition_roles(old) == {
        "original": "natural",
        "predicted": "system",
        "mismatched": "mismatched",
    }
    assert contracts.upgrade_manifest(upgraded) is upgraded


def test_version_1_is_held_to_its_own_schema_and_the_rules_across_fields():
    old = v1_manifest(3)
    old["stimuli"][0]["kind"] = "motion"  # a version-2 key in a version-1 manifest
    old["stimuli"][2]["donor"] = None  # utt_0000/mismatched
    old["conditions"].append({"name": "x"})
    problems = _problems(old)
    assert any(p.startswith("m.json: stimuli[0]: unknown key(s) ['kind']") for p in problems), problems
    assert any(
        p.startswith("m.json: stimuli[2].donor: a mismatched stimulus needs a donor") for p in problems
    )
    assert any(p.startswith("m.json: conditions[3]: expected ") for p in problems), problems


def test_a_version_1_manifest_of_one_condition_stays_what_version_1_allowed():
    old = v1_manifest(2)
    old["conditions"] = ["original"]
    old["stimuli"] = [s for s in old["stimuli"] if s["condition"] == "original"]
    assert _problems(old) == []


@pytest.mark.parametrize("version", [0, 3, "2", True, None])
def test_an_unknown_version_is_the_one_problem(version):
    assert _problems(v2_manifest(2) | {"schema_version": version}) == [
        f"m.json: schema_version: this app reads versions 1 and 2, got {version!r}"
    ]


# ----------------------------------------------------------------------- checks.json: rating clips


def _checks(clips: list[dict]) -> dict:
    return {
        "schema_version": 1,
        "created_utc": "2026-12-13T13:00:00Z",
        "generator": {"version": "test", "synthesiser": None},
        "clips": clips,
    }


def _clip(clip_id: str, kind: str, answer: int | None, language: str = "en") -> dict:
    return {
        "id": clip_id, "language": language, "kind": kind, "answer": answer, "text": None, "source": "file",
        "path": f"checks/{language}/{clip_id}.wav", "sha256": "0" * 64, "sr": 16000, "n_samples": 16000,
        "duration_s": 1.0,
    }  # fmt: skip


def test_rating_clips_ask_for_one_slider_value():
    doc = _checks(
        [_clip(contracts.rating_id(v), "rating", v, lang) for v in (0, 23, 100) for lang in ("ja", "en")]
    )
    assert contracts.checks_problems(doc) == []
    assert contracts.rating_id(48) == "rate-48" and contracts.RATING_PREFIX == "rate-"


@pytest.mark.parametrize(
    "clip, message",
    [
        (
            _clip("rate-23", "rating", 24),
            "a rating clip has id rate-N and answer N (0..100), got id 'rate-23' and answer 24",
        ),
        (_clip("rate-101", "rating", 101), "got id 'rate-101' and answer 101"),
        (_clip("rate-x", "rating", None), "got id 'rate-x' and answer None"),
        (_clip("rate-5", "instruction", 5), ".id: 'rate-5': ids starting with 'rate-' are the rating clips'"),
    ],
)
def test_each_rating_rule_names_the_clip(clip, message):
    problems = contracts.checks_problems(_checks([clip]), source="c.json")
    assert any(p.startswith(f"c.json: clips[0]{message}") or message in p for p in problems), problems
