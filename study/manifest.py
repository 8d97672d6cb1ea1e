"""Reading the generator's stimulus manifest (docs/manifest.md) into the study database: `flask load-stimuli`.

The structure is the contract's (contracts.manifest_problems); here the manifest is matched to the study
definition and every file's sha256 re-verified before anything is written, and so is the folder's checks.json
(the spoken checks, study/checks.py). Loading the same manifest again
changes nothing, and a different study is refused unless `replace` makes it the active one.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flask import current_app
from sqlalchemy import select, update

from contracts import CHECKS_NAME, NATURAL, manifest_problems, upgrade_manifest
from study.checks import read_checks
from study.db import write_transaction
from study.definition import DEFAULT_DEFINITION, StudyDefinition, load_definition
from study.files import sha256_file, sha256_json
from study.models import Stimulus, Study, Utterance
from study.protocols import SIDE_BY_SIDE, SLIDERS


class ManifestError(ValueError):
    """A manifest that does not match docs/manifest.md, its files or the study; one line per problem, each
    naming the file and the field."""


def read_manifest(path: Path) -> object:
    """The parsed JSON of a manifest file; ManifestError when it is missing or not JSON (with the line)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such manifest file") from None
    except UnicodeDecodeError as exc:
        raise ManifestError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except OSError as exc:
        raise ManifestError(f"{path}: cannot be read ({exc.strerror})") from None


def definition_problems(data: dict[str, Any], definition: StudyDefinition, src: str) -> list[str]:
    """Whether a (version 2) manifest fits the definition: every condition the definition names is in it
    (the manifest may hold more), a hidden reference is a natural recording, enough utterances (the
    side-by-side design shows each once: exactly n_trials), and one kind of stimulus (motion or video) per
    page where the page plays one clock for all (side-by-side, pairwise). Fields of the wrong type are left to
    the contract's problems."""
    problems = []
    conditions = data.get("conditions")
    if not isinstance(conditions, list) or not all(isinstance(c, dict) for c in conditions):
        return problems
    roles = {c.get("name"): c.get("role") for c in conditions}
    missing = [c for c in definition.conditions if c not in roles]
    if missing:
        problems.append(
            f"{src}: conditions: the study definition uses {list(definition.conditions)}; the manifest has "
            f"{list(roles)}, not {missing}"
        )
    for name in definition.reference_conditions:
        if name in roles and roles[name] != NATURAL:
            problems.append(
                f"{definition.source}: reference_conditions: {name!r} is a hidden reference, but "
                f"the manifest {src} gives it role {roles[name]!r}, not {NATURAL!r}"
            )
    utterances = data.get("utterances")
    if isinstance(utterances, list):
        n = len(utterances)
        if definition.protocol == SIDE_BY_SIDE and n != definition.n_trials:
            problems.append(
                f"{src}: utterances: the study definition has n_trials = {definition.n_trials}, "
                f"the manifest {n} utterances"
            )
        elif n < definition.n_trials:
            problems.append(
                f"{src}: utterances: the study definition shows n_trials = {definition.n_trials} pages, each "
                f"a different utterance, the manifest has {n}"
            )
    stimuli = data.get("stimuli")
    if definition.protocol != SLIDERS and isinstance(stimuli, list):
        kinds = {
            s.get("kind")
            for s in stimuli
            if isinstance(s, dict) and s.get("condition") in definition.conditions
        }
        if len(kinds) > 1:
            problems.append(
                f"{src}: stimuli: a {definition.protocol} page plays all its figures on one clock, so its "
                f"stimuli are all motion or all video; the definition's conditions have "
                f"{sorted(map(str, kinds))}"
            )
    return problems


def file_problems(data: dict[str, Any], root: Path, src: str) -> list[str]:
    """Every listed file present under `root` with the sha256 the manifest gives."""
    entries = [(f"utterances[{i}].audio", u["audio"]) for i, u in enumerate(data["utterances"])]
    entries += [(f"stimuli[{i}]", s) for i, s in enumerate(data["stimuli"])]
    problems = []
    for where, entry in entries:
        path = root / entry["path"]
        if not path.is_file():
            problems.append(f"{src}: {where}.path: file {path} does not exist")
            continue
        try:
            digest = sha256_file(path)
        except OSError as exc:
            problems.append(f"{src}: {where}.path: file {path} cannot be read ({exc.strerror})")
            continue
        if digest != entry["sha256"]:
            problems.append(
                f"{src}: {where}.sha256: {entry['path']} has sha256 {digest}, "
                f"the manifest says {entry['sha256']}"
            )
    return problems


def validate_manifest(manifest_path: Path, definition: StudyDefinition) -> dict[str, Any]:
    """Read and check a manifest, its fit to the definition and every file it names; returns the parsed
    JSON, else ManifestError with every problem (the files are checked only once the structure is sound)."""
    src = Path(manifest_path)
    data = read_manifest(src)
    problems = manifest_problems(data, source=str(src))
    if isinstance(data, dict):
        data = upgrade_manifest(data)  # a version-1 manifest, as version 2 (parts of the wrong type kept)
        problems += definition_problems(data, definition, str(src))
    if not problems:
        problems = file_problems(data, src.parent, str(src))
    if problems:
        raise ManifestError("\n".join(problems))
    return data


def load_stimuli(
    manifest_path: str | Path, *, definition_path: str | Path | None = None, replace: bool = False
) -> str:
    """Validate the manifest and store it with the definition as the active study; returns what was done."""
    manifest_path = Path(manifest_path).resolve()
    definition_path = definition_path or current_app.config.get("DEFINITION") or DEFAULT_DEFINITION
    definition, raw_definition = load_definition(definition_path)
    data = validate_manifest(manifest_path, definition)
    checks, problems = read_checks(manifest_path.parent, definition)
    if problems:
        raise ManifestError("\n".join(problems))
    manifest_sha = sha256_file(manifest_path)
    checks_sha = sha256_file(manifest_path.parent / CHECKS_NAME)
    definition_sha = sha256_json(raw_definition)
    with write_transaction() as session:
        existing = session.scalars(select(Study).where(Study.study_id == data["study_id"])).one_or_none()
        active = session.scalars(select(Study).where(Study.is_active)).one_or_none()
        if existing is not None:
            if existing.manifest_sha256 != manifest_sha:
                raise ManifestError(
                    f"{manifest_path}: study_id: {data['study_id']!r} is already loaded from a different "
                    f"manifest (sha256 {existing.manifest_sha256[:12]}..., this one {manifest_sha[:12]}...); "
                    "a study's stimuli "
                    "never change under collected answers: give the new set its own study_id"
                )
            if existing.checks_sha256 != checks_sha:
                raise ManifestError(
                    f"{manifest_path.parent / CHECKS_NAME}: study {data['study_id']!r} was loaded with other "
                    "spoken checks; the checks never change under collected answers: give the new set its "
                    "own study_id"
                )
            if existing.definition_sha256 != definition_sha:
                raise ManifestError(
                    f"{manifest_path}: study {data['study_id']!r} was loaded with another definition than "
                    f"{definition_path}; answers collected under one definition are not continued under "
                    "another"
                )
            if existing.is_active:
                return f"study {data['study_id']!r} is already loaded and active: nothing changed"
            if not replace:
                raise ManifestError(
                    f"{manifest_path}: study {data['study_id']!r} is loaded but {active.study_id!r} is "
                    "active; "
                    "pass --replace to make it active again"
                )
            session.execute(update(Study).values(is_active=False))
            existing.is_active = True
            return f"study {data['study_id']!r} is active again"
        if active is not None and not replace:
            raise ManifestError(
                f"{manifest_path}: study_id: the database runs study {active.study_id!r}; refusing to load "
                f"{data['study_id']!r} beside it (pass --replace to make the new study the active one; "
                "the old one's answers stay in the database)"
            )
        session.execute(update(Study).values(is_active=False))
        study = Study(
            study_id=data["study_id"],
            manifest_sha256=manifest_sha,
            manifest=data,
            definition=raw_definition,
            definition_sha256=definition_sha,
            stimuli_dir=str(manifest_path.parent),
            fps=float(data["fps"]),
            checks=checks,
            checks_sha256=checks_sha,
            protocol=definition.protocol,
            is_active=True,
        )
        session.add(study)
        by_name: dict[str, Utterance] = {}
        for i, u in enumerate(data["utterances"]):
            utt = Utterance(
                study=study,
                manifest_index=i,
                utterance_id=u["utterance"],
                audio_path=u["audio"]["path"],
                audio_sha256=u["audio"]["sha256"],
                sr=u["audio"]["sr"],
                n_samples=u["audio"]["n_samples"],
                duration_s=float(u["duration_s"]),
            )
            session.add(utt)
            by_name[utt.utterance_id] = utt
        for s in data["stimuli"]:
            session.add(
                Stimulus(
                    utterance=by_name[s["utterance"]],
                    stimulus_id=s["id"],
                    condition=s["condition"],
                    path=s["path"],
                    sha256=s["sha256"],
                    duration_s=float(s["duration_s"]),
                    fps=float(s["fps"]),
                    n_frames=s["n_frames"],
                    donor=s.get("donor"),
                    kind=s["kind"],
                    container=s.get("container"),
                )
            )
    n = len(data["utterances"])
    n_conditions = len(definition.conditions)
    listed = len(data["conditions"])
    of = "" if listed == n_conditions else f" (of the manifest's {listed})"
    n_clips = len(checks["clips"])
    return (
        f"loaded study {data['study_id']!r}: {n} utterances x {n_conditions} conditions{of} and {n_clips} "
        "spoken check clips, all sha256 verified"
    )
