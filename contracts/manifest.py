"""The stimulus manifest contract (docs/manifest.md): manifest.schema.json (version 2) plus the rules across
fields that no JSON Schema states; version 1 (manifest.v1.schema.json) is still read and upgraded in memory.
Used by the generator's writer and check-stimuli and by the study's load-stimuli; no file access here (each
side re-verifies the files itself).
"""

from __future__ import annotations

import copy
import math
from collections import Counter
from typing import Any

from contracts.validation import ContractError, got, schema_problems

SCHEMA_VERSION = 2
SCHEMA_FILES = {1: "manifest.v1.schema.json", 2: "manifest.schema.json"}
SCHEMA_FILE = SCHEMA_FILES[SCHEMA_VERSION]
MANIFEST_NAME = "manifest.json"
# the roles a condition plays (docs/manifest.md, Conditions and roles)
NATURAL, MISMATCHED, SYSTEM = "natural", "mismatched", "system"
ROLES = (NATURAL, MISMATCHED, SYSTEM)
# the role whose stimuli, and only they, name the donor utterance their motion was cut from
DONOR_ROLE = MISMATCHED
# version 1's name of that condition (the paper's three: original, predicted, mismatched)
DONOR_CONDITION = "mismatched"
# how a version-1 condition name is upgraded to a role; any other name was the checkpoint's prediction
V1_ROLES = {"original": NATURAL, "mismatched": MISMATCHED}
KINDS = ("motion", "video")
# a video's container -> (its video codec, its audio codec): what every browser the study supports plays
VIDEO_CODECS = {"mp4": ("h264", "aac"), "webm": ("vp9", "opus")}
VIDEO_KEYS = ("container", "video_codec", "audio_codec", "width", "height")
MOTION_SUFFIX = ".bvh"
# duration_s against its formula ((n_frames - 1) / fps, n_frames / fps, n_samples / sr): a writer may round
# it to the ms
DURATION_ATOL_S = 1e-3
# a stimulus's fps against the manifest's: the same number, written twice
FPS_REL_TOL = 1e-6
# "within one frame" of the audio, with room for the float rounding of both durations
FRAME_SLACK_S = 1e-6


def upgrade_manifest(manifest: dict[str, Any]) -> dict[str, Any]:
    """A version-1 manifest as version 2, in memory (a new dict; the argument is not changed).

    Each condition name becomes {name, role, origin}: `original` the natural recording, `mismatched` the
    mismatched recording, any other name a system whose motion the generator block's checkpoint predicted;
    every stimulus gets kind `motion`. Parts of the wrong type are kept as they are, for the checks to name.
    A manifest that is not version 1 is returned unchanged (the same object).
    """
    if not isinstance(manifest, dict) or manifest.get("schema_version") != 1:
        return manifest
    out = copy.deepcopy(manifest)
    out["schema_version"] = SCHEMA_VERSION
    gen = out.get("generator")
    checkpoint_sha256 = gen.get("checkpoint_sha256") if isinstance(gen, dict) else None
    if isinstance(out.get("conditions"), list):
        out["conditions"] = [_v1_condition(c, checkpoint_sha256) for c in out["conditions"]]
    if isinstance(out.get("stimuli"), list):
        out["stimuli"] = [{**s, "kind": "motion"} if isinstance(s, dict) else s for s in out["stimuli"]]
    return out


def _v1_condition(name: object, checkpoint_sha256: object) -> object:
    if not isinstance(name, str):
        return name
    role = V1_ROLES.get(name, SYSTEM)
    origin: dict[str, Any] = {"type": "recording"}
    if role == SYSTEM:
        origin = {"type": "checkpoint", "checkpoint_sha256": checkpoint_sha256}
    return {"name": name, "role": role, "origin": origin}


def manifest_problems(manifest: object, *, source: str = MANIFEST_NAME) -> list[str]:
    """Every way a parsed manifest breaks the contract, one line each naming `source` and the field; [] when
    it is well-formed. Version 1 is checked against its own schema, then upgraded and held to the rules
    across fields. An unknown schema_version is the only problem reported (the rest would be noise)."""
    if not isinstance(manifest, dict):
        return [f"{source}: <top>: the manifest must be a JSON object, got {got(manifest)}"]
    version = manifest.get("schema_version")
    if "schema_version" in manifest and (isinstance(version, bool) or version not in SCHEMA_FILES):
        readable = " and ".join(str(v) for v in SCHEMA_FILES)
        return [f"{source}: schema_version: this app reads versions {readable}, got {version!r}"]
    schema = SCHEMA_FILES.get(version, SCHEMA_FILE)  # type: ignore[arg-type]  # an int: checked above
    return schema_problems(manifest, schema, source=source) + cross_field_problems(
        upgrade_manifest(manifest), source=source
    )


def check_manifest(manifest: object, *, source: str = MANIFEST_NAME) -> dict[str, Any]:
    """The manifest as version 2 when it is well-formed (a version-2 manifest itself, a version-1 one
    upgraded: upgrade_manifest); else ContractError with every problem."""
    problems = manifest_problems(manifest, source=source)
    if problems:
        raise ContractError(problems)
    return upgrade_manifest(manifest)  # type: ignore[arg-type]  # a dict: manifest_problems checked it


def condition_roles(manifest: dict[str, Any]) -> dict[str, str]:
    """Condition name -> role of a well-formed manifest of either version, in the writer's order."""
    upgraded = upgrade_manifest(manifest)
    return {c["name"]: c["role"] for c in upgraded["conditions"]}


def _number(value: Any) -> float | None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    return float(value) if ok else None


def _count(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value > 0 else None


def _entries(manifest: dict[str, Any], key: str) -> list[tuple[int, dict[str, Any]]]:
    value = manifest.get(key)
    return [(i, e) for i, e in enumerate(value) if isinstance(e, dict)] if isinstance(value, list) else []


def _audio_durations(manifest: dict[str, Any], source: str, problems: list[str]) -> dict[str, float | None]:
    """utterance name -> its audio's duration_s (None when not a number); problems of utterances[] added."""
    durations: dict[str, float | None] = {}
    for i, utt in _entries(manifest, "utterances"):
        where = f"{source}: utterances[{i}]"
        name, duration_s = utt.get("utterance"), _number(utt.get("duration_s"))
        if not isinstance(name, str):
            continue
        if name in durations:
            problems.append(f"{where}.utterance: {name!r} is listed twice")
        durations[name] = duration_s
        audio = utt.get("audio")
        sr = _count(audio.get("sr")) if isinstance(audio, dict) else None
        n_samples = _count(audio.get("n_samples")) if isinstance(audio, dict) else None
        if duration_s is not None and sr and n_samples and abs(duration_s - n_samples / sr) > DURATION_ATOL_S:
            problems.append(
                f"{where}.duration_s: is {duration_s}, but n_samples / sr = {n_samples} / {sr} = "
                f"{n_samples / sr:.4f}"
            )
    return durations


def _roles(manifest: dict[str, Any], source: str, problems: list[str]) -> dict[str, str | None]:
    """condition name -> role (None when not one of ROLES); a name listed twice is a problem."""
    roles: dict[str, str | None] = {}
    for i, cond in _entries(manifest, "conditions"):
        name, role = cond.get("name"), cond.get("role")
        if not isinstance(name, str):
            continue
        if name in roles:
            problems.append(f"{source}: conditions[{i}].name: {name!r} is listed twice")
        roles.setdefault(name, role if role in ROLES else None)
    return roles


def cross_field_problems(manifest: dict[str, Any], *, source: str = MANIFEST_NAME) -> list[str]:
    """The rules across fields of version 2 (docs/manifest.md), checked on whatever parts have the right
    types."""
    problems: list[str] = []
    audio_s = _audio_durations(manifest, source, problems)
    roles = _roles(manifest, source, problems)
    fps = _number(manifest.get("fps"))
    seen: dict[tuple[str, str], int] = {}
    for i, stim in _entries(manifest, "stimuli"):
        where = f"{source}: stimuli[{i}]"
        utt, cond, donor = stim.get("utterance"), stim.get("condition"), stim.get("donor")
        if not isinstance(utt, str) or not isinstance(cond, str):
            continue
        if isinstance(stim.get("id"), str) and stim["id"] != f"{utt}/{cond}":
            problems.append(f"{where}.id: {stim['id']!r}, expected {utt}/{cond} (UTTERANCE/CONDITION)")
        if utt not in audio_s:
            problems.append(f"{where}.utterance: {utt!r} is not among utterances[]")
        if cond not in roles:
            problems.append(f"{where}.condition: {cond!r} is not one of {list(roles)}")
        if (utt, cond) in seen:
            problems.append(
                f"{where}: a second stimulus for {utt}/{cond} (the first is stimuli[{seen[utt, cond]}])"
            )
        seen.setdefault((utt, cond), i)
        role = roles.get(cond)
        if role == DONOR_ROLE and (not isinstance(donor, str) or donor == utt):
            problems.append(
                f"{where}.donor: a {DONOR_ROLE} stimulus needs a donor other than {utt!r}, got {donor!r}"
            )
        elif role in (NATURAL, SYSTEM) and donor is not None:
            problems.append(
                f"{where}.donor: only {DONOR_ROLE} stimuli have a donor ({cond!r} is a {role} condition), "
                f"got {donor!r}"
            )
        if stim.get("kind") == "video":
            problems += _video_problems(stim, where, audio_s.get(utt))
        elif stim.get("kind") == "motion":
            problems += _motion_problems(stim, where, fps, audio_s.get(utt))
    missing = [f"{u}/{c}" for u in audio_s for c in roles if (u, c) not in seen]
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        problems.append(f"{source}: stimuli: no stimulus for {missing[:5]}{more}")
    problems += _generator_problems(manifest, source, fps, len(audio_s))
    paths = [
        u["audio"].get("path")
        for _, u in _entries(manifest, "utterances")
        if isinstance(u.get("audio"), dict)
    ]
    paths += [s.get("path") for _, s in _entries(manifest, "stimuli")]
    twice = sorted(p for p, n in Counter(p for p in paths if isinstance(p, str)).items() if n > 1)
    if twice:
        problems.append(f"{source}: files listed more than once: {twice[:5]}")
    return problems


def _lasts_its_audio(
    what: str, duration_s: float, expected_s: float, formula: str, fps: float, audio_s: float | None
) -> list[str]:
    """duration_s is its formula's value, and within one frame of the audio's duration (messages after the
    stimulus's `where`)."""
    if abs(duration_s - expected_s) > DURATION_ATOL_S:
        return [f".duration_s: is {duration_s}, but {formula} = {expected_s:.4f}"]
    if audio_s is not None and abs(duration_s - audio_s) > 1 / fps + FRAME_SLACK_S:
        return [
            f".duration_s: the {what} lasts {duration_s:.4f} s, its audio {audio_s:.4f} s: more than one "
            "frame apart"
        ]
    return []


def _motion_problems(stim: dict[str, Any], where: str, fps: float | None, audio_s: float | None) -> list[str]:
    s_fps, n_frames, duration_s = (
        _number(stim.get("fps")),
        _count(stim.get("n_frames")),
        _number(stim.get("duration_s")),
    )
    problems = []
    present = [k for k in VIDEO_KEYS if k in stim]
    if present:
        problems.append(f"{where}: a motion stimulus has no {', '.join(present)} (those are a video's)")
    path = stim.get("path")
    if isinstance(path, str) and not path.endswith(MOTION_SUFFIX):
        problems.append(f"{where}.path: a motion stimulus is a {MOTION_SUFFIX} file, got {path!r}")
    if s_fps and fps and not math.isclose(s_fps, fps, rel_tol=FPS_REL_TOL):
        problems.append(f"{where}.fps: is {s_fps}, the manifest's fps is {fps}")
    if s_fps and n_frames and duration_s is not None:
        lasts = _lasts_its_audio(
            "motion", duration_s, (n_frames - 1) / s_fps, "(n_frames - 1) / fps", s_fps, audio_s
        )
        problems += [where + line for line in lasts]
    return problems


def _video_problems(stim: dict[str, Any], where: str, audio_s: float | None) -> list[str]:
    s_fps, n_frames, duration_s = (
        _number(stim.get("fps")),
        _count(stim.get("n_frames")),
        _number(stim.get("duration_s")),
    )
    problems = []
    container = stim.get("container")
    codecs = VIDEO_CODECS.get(container) if isinstance(container, str) else None
    found = (stim.get("video_codec"), stim.get("audio_codec"))
    if codecs and all(isinstance(c, str) for c in found) and found != codecs:
        problems.append(
            f"{where}: a {container} video holds {codecs[0]} + {codecs[1]}, got video_codec {found[0]!r} and "
            f"audio_codec {found[1]!r}"
        )
    path = stim.get("path")
    if codecs and isinstance(path, str) and not path.endswith(f".{container}"):
        problems.append(f"{where}.path: a {container} video's name ends in .{container}, got {path!r}")
    if s_fps and n_frames and duration_s is not None:
        lasts = _lasts_its_audio("video", duration_s, n_frames / s_fps, "n_frames / fps", s_fps, audio_s)
        problems += [where + line for line in lasts]
    return problems


def _generator_problems(
    manifest: dict[str, Any], source: str, fps: float | None, n_utterances: int
) -> list[str]:
    """generator.stimuli describes this very set: its study_id, fps and number of utterances."""
    gen = manifest.get("generator")
    cfg = gen.get("stimuli") if isinstance(gen, dict) else None
    if not isinstance(cfg, dict):
        return []
    where = f"{source}: generator.stimuli"
    problems = []
    study_id = manifest.get("study_id")
    if isinstance(cfg.get("study_id"), str) and isinstance(study_id, str) and cfg["study_id"] != study_id:
        problems.append(
            f"{where}.study_id: {cfg['study_id']!r}, the manifest's study_id is {manifest.get('study_id')!r}"
        )
    cfg_fps = _number(cfg.get("fps"))
    if cfg_fps and fps and not math.isclose(cfg_fps, fps, rel_tol=FPS_REL_TOL):
        problems.append(f"{where}.fps: {cfg_fps}, the manifest's fps is {fps}")
    if _count(cfg.get("n_utterances")) and n_utterances and cfg["n_utterances"] != n_utterances:
        problems.append(f"{where}.n_utterances: {cfg['n_utterances']}, but utterances[] lists {n_utterances}")
    return problems
