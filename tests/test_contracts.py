"""The file contracts between the three packages (contracts/): the docs say what the schema files say, both
sides use the contract's columns and rules, every fixture manifest and checks.json is valid, and every rule of
the manifest and of the spoken checks refuses what it should with a message naming the field.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import pytest
from manifest_builder import v2_manifest

import contracts
from analysis import ratings as analysis_ratings
from contracts.manifest import DURATION_ATOL_S
from contracts.validation import load_schema
from study import export as study_export
from study import recruitment as study_recruitment
from study.definition import DEFAULT_DEFINITION, load_definition
from study.protocols import POSITIONS
from study.schema import RATINGS_EXPORT_VIEW
from study.testing import write_check_clips, write_stimulus_folder

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


# ---------------------------------------------------------------- the docs and the schema files agree


def _doc_table_rows(name: str, section: str | None = None) -> list[str]:
    """The column rows (`| `name` | ... |`) of a doc, or of its `## section` only."""
    text = (DOCS / name).read_text(encoding="utf-8")
    if section is not None:
        text = text.split(f"\n## {section}", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `[A-Za-z_]+` \|.*\|$", text, flags=re.MULTILINE)


EXPORT_SECTIONS = {
    "The ratings": (contracts.EXPORT_SPEC, "contracts/export.schema.json"),
    "The trials file (`OUT.trials.csv`)": (contracts.TRIALS_SPEC, "contracts/trials.schema.json"),
    "The recruitment file (`flask --app study export-recruitment -o REC.csv`)": (
        contracts.RECRUITMENT_SPEC,
        "contracts/recruitment.schema.json",
    ),
}


@pytest.mark.parametrize("section", EXPORT_SECTIONS)
def test_each_export_doc_table_is_its_schema(section):
    spec, schema = EXPORT_SECTIONS[section]
    expected = [f"| `{c.name}` | {c.type_text()} | {c.meaning} |" for c in spec]
    assert _doc_table_rows("export.md", section) == expected
    assert schema in (DOCS / "export.md").read_text(encoding="utf-8")


def test_the_studys_writers_use_the_contracts_columns():
    assert study_export.TRIALS_COLUMNS is contracts.TRIALS_COLUMNS
    assert study_recruitment.RECRUITMENT_COLUMNS is contracts.RECRUITMENT_COLUMNS
    assert contracts.RECRUITMENT_COLUMNS[:4] == ("participant_id", "PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
    # the shareable files never hold a recruitment id
    for columns in (contracts.EXPORT_COLUMNS, contracts.TRIALS_COLUMNS):
        assert not {"PROLIFIC_PID", "STUDY_ID", "SESSION_ID"} & set(columns)


def test_export_columns_are_the_contracts_on_every_side():
    # today's 11 columns in their places, other_condition (pairwise) added last
    assert (
        contracts.EXPORT_COLUMNS[:2] == ("participant_id", "list_id") and len(contracts.EXPORT_COLUMNS) == 12
    )
    assert contracts.EXPORT_COLUMNS[-1] == "other_condition"
    assert tuple(study_export.EXPORT_COLUMNS) == contracts.EXPORT_COLUMNS
    assert tuple(analysis_ratings.EXPORT_COLUMNS) == contracts.EXPORT_COLUMNS
    view_columns = re.findall(r" AS ([a-z_]+)", RATINGS_EXPORT_VIEW.split("FROM")[0])
    assert tuple(view_columns) == contracts.EXPORT_COLUMNS


def test_the_rating_range_and_positions_hold_every_protocols():
    """The contract's range and positions hold every shipped definition's scale and positions (the data
    dictionary beside each export states its own scale); the study's positions are the contract's."""
    rating = next(c for c in contracts.EXPORT_SPEC if c.name == "rating")
    position = next(c for c in contracts.EXPORT_SPEC if c.name == "position")
    assert position.values == POSITIONS
    scales = set()
    for path in sorted(DEFAULT_DEFINITION.parent.glob("*.json")):
        definition, _ = load_definition(path)
        assert rating.minimum <= definition.scale_min < definition.scale_max <= rating.maximum
        assert set(definition.positions) <= set(position.values)
        scales.add((definition.protocol, definition.scale_min, definition.scale_max))
    assert scales == {("side-by-side", 1, 7), ("sliders", 0, 100), ("pairwise", -2, 2)}


def test_the_dictionary_doc_and_schema_agree_with_the_analysis():
    """docs/analysis.md's example dictionary is valid, and the analysis reads what the schema requires."""
    text = (DOCS / "analysis.md").read_text(encoding="utf-8").split("## What the analysis reads", 1)[1]
    example = json.loads(re.search(r"```json\n(.*?)```", text, flags=re.S).group(1))
    assert contracts.dictionary_problems(example) == []
    schema = load_schema(contracts.DICTIONARY_SCHEMA_FILE)
    keys = re.findall(r"^\| `([a-z_.]+)` \| (yes|no)", text, flags=re.M)
    required = {k for k, need in keys if need.startswith("yes") and "." not in k}
    assert required - {"questions[].id"} <= set(schema["required"]) | {"questions"}
    assert contracts.dictionary_problems(example | {"protocol": "mushra"}, source="d.json") == [
        "d.json: protocol: must be one of ['side-by-side', 'sliders', 'pairwise'], got 'mushra'"
    ]


def _doc_examples() -> list[dict]:
    """The JSON blocks of docs/manifest.md: the whole manifest, then a video stimulus."""
    text = (DOCS / "manifest.md").read_text(encoding="utf-8")
    return [json.loads(block) for block in re.findall(r"```json\n(.*?)```", text, flags=re.S)]


def _keys(value: object) -> set[str]:
    return {k for k in value if k != "..."} if isinstance(value, dict) else set()


def test_the_manifest_doc_example_has_the_schemas_keys_at_every_level():
    schema, (example, video) = load_schema("manifest.schema.json"), _doc_examples()
    props = schema["properties"]
    assert _keys(example) == set(props) == set(schema["required"])
    assert _keys(example["generator"]) == set(props["generator"]["properties"])
    assert set(props["generator"]["properties"]["stimuli"]["required"]) <= _keys(
        example["generator"]["stimuli"]
    )
    condition = props["conditions"]["items"]
    assert all(
        _keys(c) == set(condition["properties"]) == set(condition["required"]) for c in example["conditions"]
    )
    assert {c["role"] for c in example["conditions"]} == set(condition["properties"]["role"]["enum"])
    utterance = props["utterances"]["items"]
    assert _keys(example["utterances"][0]) == set(utterance["properties"])
    assert _keys(example["utterances"][0]["audio"]) == set(utterance["properties"]["audio"]["properties"])
    stimulus = props["stimuli"]["items"]
    for stim in example["stimuli"]:
        assert _keys(stim) == set(stimulus["required"]) == set(stim) and stim["kind"] == "motion"
    assert _keys(video) == set(stimulus["properties"]) and video["kind"] == "video"
    assert contracts.manifest_problems(example | {"stimuli": example["stimuli"][:1]}) != []  # placeholders


def test_the_manifest_doc_states_the_schemas_fields_and_numbers():
    text = (DOCS / "manifest.md").read_text(encoding="utf-8")
    schema = load_schema("manifest.schema.json")
    assert "contracts/manifest.schema.json" in text and "manifest_problems" in text
    assert "manifest.v1.schema.json" in text and "upgrade_manifest" in text
    named: set[str] = set()

    def collect(node: object) -> None:
        if isinstance(node, dict):
            named.update(node.get("properties", {}))
            for value in node.values():
                collect(value)

    collect(schema)
    table = re.findall(r"^\| (`[^|]+`) \|", text, flags=re.MULTILINE)
    documented = {f.strip("`").removesuffix("[]") for cell in table for f in cell.split(", ")}
    assert documented <= named, documented - named
    assert named - {"config", "stimuli", "version", "checkpoint_sha256", "postprocess", "seed"} <= {
        *documented,
        "id",
        "utterance",
        "condition",
        "audio",
        "n_utterances",
        "target_dbfs",
        "audio_level_dbfs",
    }
    assert schema["properties"]["stimuli"]["items"]["properties"]["n_frames"]["minimum"] == 1
    motion_rule = schema["properties"]["stimuli"]["items"]["allOf"][1]
    assert motion_rule["if"]["properties"]["kind"]["const"] == "motion"
    assert motion_rule["then"]["properties"]["n_frames"]["minimum"] == 2
    assert "`n_frames` >= 2 for motion and >= 1 for video" in text
    assert f"within {DURATION_ATOL_S:g} s" in text
    assert "writer's order" in text and "SET" in text  # the one rule for the order of conditions
    for role in contracts.ROLES:
        assert f"- `{role}`:" in text
    for container, (video_codec, audio_codec) in contracts.VIDEO_CODECS.items():
        assert f"`{container}` with `{video_codec}` and `{audio_codec}`" in text


# ---------------------------------------------------------------- every fixture manifest is valid


def test_the_study_fixture_manifest_is_valid(tmp_path):
    path = write_stimulus_folder(tmp_path / "stimuli")
    fixture = json.loads(path.read_text())
    assert contracts.manifest_problems(fixture, source=str(path)) == []
    assert fixture["schema_version"] == contracts.SCHEMA_VERSION == 2  # fixtures write the current version
    few = write_stimulus_folder(tmp_path / "few", study_id="few", n_utterances=3)
    assert contracts.manifest_problems(json.loads(few.read_text())) == []


@pytest.mark.slow
def test_the_generators_demo_stimuli_manifest_is_valid(stimulus_set):
    folder, manifest = stimulus_set  # tests/conftest.py: trains a tiny model, then `make_stimuli`
    assert contracts.manifest_problems(manifest) == []
    on_disk = json.loads((folder / contracts.MANIFEST_NAME).read_text(encoding="utf-8"))
    assert on_disk == manifest


# ---------------------------------------------------------------- each rule refuses what it should


@pytest.fixture(scope="module")
def good() -> dict:
    return v2_manifest(n_utterances=4)


def _mismatched(m: dict) -> int:
    return next(i for i, s in enumerate(m["stimuli"]) if s["condition"] == "mismatched")


BREAKS = {
    "not an object": (lambda m: [m], "m.json: <top>: the manifest must be a JSON object, got list"),
    "schema version": (
        lambda m: m | {"schema_version": 3},
        "m.json: schema_version: this app reads versions 1 and 2, got 3",
    ),
    "missing key": (lambda m: {k: v for k, v in m.items() if k != "fps"}, "m.json: fps: is missing"),
    "unknown key": (lambda m: m | {"colour": "red"}, "m.json: <top>: unknown key(s) ['colour']"),
    "created_utc": (lambda m: m | {"created_utc": "yesterday"}, "m.json: created_utc: must be an ISO 8601"),
    "fps a string": (lambda m: m | {"fps": "60"}, "m.json: fps: expected int or float, got str '60'"),
    "fps zero": (lambda m: m | {"fps": 0}, "m.json: fps: must be > 0, got 0"),
    "conditions twice": (
        lambda m: m | {"conditions": [*m["conditions"], m["conditions"][0] | {"role": "system"}]},
        "m.json: conditions[3].name: 'original' is listed twice",
    ),
    "one condition": (
        lambda m: m | {"conditions": m["conditions"][:1]},
        "m.json: conditions: must hold at least 2 item(s), got 1",
    ),
    "role": (
        lambda m: m | {"conditions": [m["conditions"][0] | {"role": "reference"}, *m["conditions"][1:]]},
        "m.json: conditions[0].role: must be one of ['natural', 'mismatched', 'system'], got 'reference'",
    ),
    "origin without type": (
        lambda m: m | {"conditions": [m["conditions"][0] | {"origin": {}}, *m["conditions"][1:]]},
        "m.json: conditions[0].origin.type: is missing",
    ),
    "a condition name only (version 1's form)": (
        lambda m: m | {"conditions": ["original", *m["conditions"][1:]]},
        "m.json: conditions[0]: expected object, got str 'original'",
    ),
    "postprocess": (
        lambda m: m | {"generator": m["generator"] | {"postprocess": "blur"}},
        "m.json: generator.postprocess: must be one of ['none', 'paper', 'savgol'], got 'blur'",
    ),
    "generator.stimuli missing": (
        lambda m: m | {"generator": {k: v for k, v in m["generator"].items() if k != "stimuli"}},
        "m.json: generator.stimuli: is missing",
    ),
    "generator.stimuli of another set": (
        lambda m: (
            m | {"generator": m["generator"] | {"stimuli": m["generator"]["stimuli"] | {"n_utterances": 9}}}
        ),
        "m.json: generator.stimuli.n_utterances: 9, but utterances[] lists 4",
    ),
}
STIMULUS_BREAKS = {  # (stimulus index or "mismatched", change, message); m.json: stimuli[i] is prefixed
    "sha256 short": (1, {"sha256": "abc"}, ".sha256: must be 64 lowercase hex digits, got 'abc'"),
    "sha256 upper case": (1, {"sha256": "A" * 64}, ".sha256: must be 64 lowercase hex digits"),
    "path escapes": (0, {"path": "../../etc/passwd"}, ".path: must be a relative path inside the stimulus"),
    "path absolute": (0, {"path": "/etc/passwd"}, ".path: must be a relative path"),
    "path backslash": (0, {"path": "motion\\x.bvh"}, ".path: must be a relative path"),
    "n_frames a bool": (0, {"n_frames": True}, ".n_frames: expected int, got bool True"),
    "n_frames one": (0, {"n_frames": 1}, ".n_frames: must be >= 2, got 1"),
    "id": (0, {"id": "utt_0000/other"}, ".id: 'utt_0000/other', expected utt_0000/original"),
    "unknown condition": (
        0, {"condition": "baseline", "id": "utt_0000/baseline"}, ".condition: 'baseline' is not one of",
    ),
    "unknown utterance": (
        0, {"utterance": "utt_9", "id": "utt_9/original"}, ".utterance: 'utt_9' is not among utterances[]",
    ),
    "donor on original": (
        0, {"donor": "utt_0003"}, ".donor: only mismatched stimuli have a donor ('original' is a natural",
    ),
    "kind missing": (0, {"kind": None}, ".kind: must be one of ['motion', 'video'], got None"),
    "a motion with a video's key": (0, {"width": 320}, ": a motion stimulus has no width (those are a video"),
    "a motion not a .bvh": (0, {"path": "motion/utt_0000/a.txt"}, ".path: a motion stimulus is a .bvh file"),
    "a video without its codecs": (0, {"kind": "video"}, ".container: is missing"),
    "donor null": ("mismatched", {"donor": None}, ".donor: a mismatched stimulus needs a donor other than"),
    "donor itself": (
        "mismatched", {"donor": "utt_0000"}, ".donor: a mismatched stimulus needs a donor other than 'utt_0",
    ),
    "duration": (0, {"duration_s": 9.0}, ".duration_s: is 9.0, but (n_frames - 1) / fps = 2.0000"),
    "fps differs": (0, {"fps": 60.0}, ".fps: is 60.0, the manifest's fps is 30.0"),
    "extra key": (0, {"colour": "red"}, ": unknown key(s) ['colour']"),
}  # fmt: skip


@pytest.mark.parametrize("change, message", BREAKS.values(), ids=BREAKS.keys())
def test_each_manifest_rule_names_the_field(good, change, message):
    problems = contracts.manifest_problems(change(copy.deepcopy(good)), source="m.json")
    assert any(p.startswith(message) for p in problems), problems


@pytest.mark.parametrize("index, change, message", STIMULUS_BREAKS.values(), ids=STIMULUS_BREAKS.keys())
def test_each_stimulus_rule_names_the_stimulus_and_field(good, index, change, message):
    m = copy.deepcopy(good)
    i = _mismatched(m) if index == "mismatched" else index
    m["stimuli"][i].update(change)
    problems = contracts.manifest_problems(m, source="m.json")
    assert any(p.startswith(f"m.json: stimuli[{i}]{message}") for p in problems), problems


def test_rules_across_the_lists(good):
    m = copy.deepcopy(good)
    dropped = m["stimuli"].pop(1)  # utt_0000/predicted
    m["utterances"][1]["duration_s"] = 5.0
    m["utterances"].append(copy.deepcopy(m["utterances"][0]))
    m["stimuli"][2]["path"] = m["stimuli"][0]["path"]
    problems = contracts.manifest_problems(m, source="m.json")
    assert f"m.json: stimuli: no stimulus for ['{dropped['id']}']" in problems
    assert "m.json: utterances[4].utterance: 'utt_0000' is listed twice" in problems
    assert any(p.startswith("m.json: utterances[1].duration_s: is 5.0, but n_samples / sr") for p in problems)
    assert any(p.startswith("m.json: stimuli[3].duration_s: the motion lasts") for p in problems), problems
    twice = sorted([m["utterances"][0]["audio"]["path"], m["stimuli"][0]["path"]])
    assert f"m.json: files listed more than once: {twice}" in problems


def test_check_manifest_raises_every_problem_at_once(good):
    assert contracts.check_manifest(good) is good
    bad = copy.deepcopy(good) | {"fps": "x", "colour": 1}
    with pytest.raises(contracts.ContractError) as info:
        contracts.check_manifest(bad, source="m.json")
    assert isinstance(info.value, ValueError) and len(info.value.problems) == 2
    assert str(info.value) == "\n".join(info.value.problems)


def test_an_export_row_is_checked_against_the_columns():
    row = ["p1", 0, 3, "utt_0001", "left", "original", "Q1", 7, 2500, "2026-12-13T13:00:00.000Z", "false", ""]
    assert contracts.export_row_problems(row) == []
    assert contracts.export_row_problems(dict(zip(contracts.EXPORT_COLUMNS, row, strict=True))) == []
    bad = [*row]
    bad[4], bad[7], bad[9] = "top", 101, "13:00"
    problems = contracts.export_row_problems(bad, source="r.csv:2")
    assert problems == [
        f"r.csv:2: position: must be one of {list(POSITIONS)}, got 'top'",
        "r.csv:2: rating: must be <= 100, got 101",
        "r.csv:2: submitted_at: must be an ISO 8601 UTC time with milliseconds, YYYY-MM-DDTHH:MM:SS.mmmZ, "
        "got '13:00'",
    ]
    assert contracts.export_row_problems(row[:-1]) == [
        "ratings export: <row>: must hold at least 12 item(s), got 11"
    ]


# ---------------------------------------------------------------- the spoken checks (checks.json)


@pytest.fixture(scope="module")
def good_checks(tmp_path_factory) -> dict:
    path = write_check_clips(tmp_path_factory.mktemp("checks"))
    return json.loads(path.read_text())


def _clip(doc: dict, clip_id: str, language: str) -> int:
    return next(i for i, c in enumerate(doc["clips"]) if (c["id"], c["language"]) == (clip_id, language))


def test_the_fixture_checks_are_valid(good_checks):
    assert contracts.checks_problems(good_checks) == []
    assert contracts.check_checks(good_checks) is good_checks


CHECKS_BREAKS = {
    "not an object": (lambda d: [d], "c.json: <top>: checks.json must be a JSON object, got list"),
    "schema version": (
        lambda d: d | {"schema_version": 2},
        "c.json: schema_version: this app reads version 1",
    ),
    "no clips": (lambda d: d | {"clips": []}, "c.json: clips: must hold at least 1 item(s), got 0"),
    "unknown key": (lambda d: d | {"voice": "x"}, "c.json: <top>: unknown key(s) ['voice']"),
    "language": (
        lambda d: {**d, "clips": [d["clips"][0] | {"language": "fr"}, *d["clips"][1:]]},
        "c.json: clips[0].language: must be one of ['ja', 'en'], got 'fr'",
    ),
    "path escapes": (
        lambda d: {**d, "clips": [d["clips"][0] | {"path": "../x.wav"}, *d["clips"][1:]]},
        "c.json: clips[0].path: must be a relative path inside the stimulus folder",
    ),
}


@pytest.mark.parametrize("change, message", CHECKS_BREAKS.values(), ids=CHECKS_BREAKS.keys())
def test_each_checks_rule_names_the_field(good_checks, change, message):
    problems = contracts.checks_problems(change(copy.deepcopy(good_checks)), source="c.json")
    assert any(p.startswith(message) for p in problems), problems


def test_the_rules_across_the_clips(good_checks):
    doc = copy.deepcopy(good_checks)
    doc["clips"].pop(_clip(doc, "digit-9", "ja"))
    d3 = _clip(doc, "digit-3", "en")
    doc["clips"][d3]["answer"] = 4  # digit-3 says 4
    d1 = _clip(doc, "digit-1", "en")
    doc["clips"][d1]["sr"] = 8000  # one digit at another rate (and then its duration disagrees)
    a2 = _clip(doc, "answer-2", "en")
    doc["clips"][a2]["duration_s"] = 9.0
    doc["clips"].append(copy.deepcopy(doc["clips"][a2]))
    doc["clips"].append(doc["clips"][0] | {"id": "digit-x", "kind": "instruction", "path": "checks/x.wav"})
    problems = contracts.checks_problems(doc, source="c.json")
    n = len(doc["clips"])
    assert (
        f"c.json: clips[{d3}]: a digit clip has id digit-D and answer D (0..9), got id 'digit-3' and answer 4"
        in problems
    )
    assert "c.json: clips: the digits in 'ja' lack ['digit-9']" in problems
    assert any(
        p.startswith("c.json: clips: the digit clips in 'en' have different sample rates [8000, 16000]")
        for p in problems
    )
    assert any(p.startswith(f"c.json: clips[{a2}].duration_s: is 9.0, but n_samples / sr") for p in problems)
    assert f"c.json: clips[{n - 2}]: a second clip 'answer-2' in 'en' (the first is clips[{a2}])" in problems
    assert (
        f"c.json: clips[{n - 1}].id: 'digit-x': ids starting with 'digit-' are the digit clips'" in problems
    )
    assert any(
        p.startswith("c.json: files listed more than once: ['checks/en/answer-2.wav'") for p in problems
    )
    with pytest.raises(contracts.ContractError) as info:
        contracts.check_checks(doc, source="c.json")
    assert info.value.problems == problems
