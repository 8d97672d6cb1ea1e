"""The file contracts between generator, study and analysis: the stimulus manifest (docs/manifest.md,
manifest.schema.json), the spoken checks beside it (checks.schema.json), and the study's exports
(docs/export.md: the ratings export.schema.json with its data dictionary dictionary.schema.json, the
trials and recruitment files), and the study definition's structure (definition.schema.json). Standard
library and jsonschema only, so every package can import it without torch, librosa, flask or pandas.
"""

from __future__ import annotations

from contracts.checks import (
    CHECKS_NAME,
    CHECKS_SCHEMA_VERSION,
    RATING_PREFIX,
    check_checks,
    checks_problems,
    digit_id,
    rating_id,
)
from contracts.export import (
    DICTIONARY_SCHEMA_FILE,
    DICTIONARY_SUFFIX,
    DICTIONARY_VERSION,
    EXPORT_COLUMNS,
    EXPORT_SPEC,
    RECRUITMENT_COLUMNS,
    RECRUITMENT_SCHEMA_FILE,
    RECRUITMENT_SPEC,
    TRIALS_COLUMNS,
    TRIALS_SCHEMA_FILE,
    TRIALS_SPEC,
    ExportColumn,
    dictionary_problems,
    export_row_problems,
    row_problems,
)
from contracts.manifest import (
    DONOR_CONDITION,
    DONOR_ROLE,
    KINDS,
    MANIFEST_NAME,
    MISMATCHED,
    NATURAL,
    ROLES,
    SCHEMA_VERSION,
    SYSTEM,
    VIDEO_CODECS,
    check_manifest,
    condition_roles,
    manifest_problems,
    upgrade_manifest,
)
from contracts.validation import ContractError

__all__ = [
    "DICTIONARY_SCHEMA_FILE",
    "DICTIONARY_SUFFIX",
    "DICTIONARY_VERSION",
    "CHECKS_NAME",
    "CHECKS_SCHEMA_VERSION",
    "DONOR_CONDITION",
    "DONOR_ROLE",
    "EXPORT_COLUMNS",
    "EXPORT_SPEC",
    "KINDS",
    "MANIFEST_NAME",
    "MISMATCHED",
    "NATURAL",
    "RATING_PREFIX",
    "RECRUITMENT_COLUMNS",
    "RECRUITMENT_SCHEMA_FILE",
    "RECRUITMENT_SPEC",
    "ROLES",
    "SCHEMA_VERSION",
    "SYSTEM",
    "TRIALS_COLUMNS",
    "TRIALS_SCHEMA_FILE",
    "TRIALS_SPEC",
    "VIDEO_CODECS",
    "ContractError",
    "ExportColumn",
    "check_checks",
    "check_manifest",
    "checks_problems",
    "condition_roles",
    "dictionary_problems",
    "digit_id",
    "export_row_problems",
    "manifest_problems",
    "rating_id",
    "row_problems",
    "upgrade_manifest",
]
