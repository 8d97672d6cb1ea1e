"""Whether a stimulus folder may receive a new set (docs/manifest.md: a folder holds one study, never
overwritten silently), for generator/stimuli.py, which stages the new set beside it, then replaces it whole.
"""

from __future__ import annotations

import json
from pathlib import Path

from contracts import MANIFEST_NAME
from generator.errors import InputError
from generator.manifest import checks_files, listed_files


class StimuliError(InputError):
    """A stimulus set that cannot be made as asked, or an output folder it may not replace (raised here and
    by generator/stimuli.py)."""


def files_to_replace(out_dir: Path, study_id: str, *, force: bool) -> list[Path]:
    """Decide whether out_dir may receive study `study_id`; returns the old files to delete ([] if none).

    A new or empty folder is fine. A folder holding another study, files that neither its manifest nor its
    checks.json lists, or (without force) the same study raises StimuliError: nothing is ever
    overwritten silently.
    """
    if not out_dir.exists():
        return []
    if not out_dir.is_dir():
        raise StimuliError(f"{out_dir}: exists and is not a folder")
    entries = sorted(p.relative_to(out_dir).as_posix() for p in out_dir.rglob("*") if not p.is_dir())
    if not entries:
        return []
    mpath = out_dir / MANIFEST_NAME
    if not mpath.is_file():
        raise StimuliError(
            f"{out_dir}: not empty ({len(entries)} files, e.g. {entries[:3]}) and holds no {MANIFEST_NAME}; "
            "choose a new or empty folder"
        )
    try:
        old = json.loads(mpath.read_text(encoding="utf-8"))
        old_id, listed = old["study_id"], set(listed_files(old)) | set(checks_files(out_dir))
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise StimuliError(
            f"{mpath}: cannot be read as a stimulus manifest ({exc}); not replacing it"
        ) from exc
    if old_id != study_id:
        raise StimuliError(
            f"{out_dir} holds study {old_id!r}; it is never overwritten by study {study_id!r}: "
            "choose another --out folder (or remove the old one yourself)"
        )
    if not force:
        raise StimuliError(
            f"{out_dir} already holds study {study_id!r} ({len(listed)} files); pass --force to replace it "
            "(its files are deleted once the new set has been written and verified)"
        )
    unlisted = [e for e in entries if e not in listed]
    if unlisted:
        raise StimuliError(
            f"{out_dir} holds {len(unlisted)} files not in its manifest (e.g. {unlisted[:3]}); "
            "not replacing it"
        )
    return [out_dir / e for e in entries]
