"""The file contracts between generator, study and analysis: the stimulus manifest (docs/manifest.md,
manifest.schema.json), the spoken checks beside it (checks.schema.json), and the study's exports
(docs/export.md: the ratings export.schema.json, the trials and recruitment files). Standard library and
jsonschema only, so every package can import it without torch, librosa, flask or pandas.
"""

from __future__ import annotations

from contracts.checks import (
    CHECKS_NAME,
    CHECKS_SCHEMA_VERSION,
    check_checks,
    checks_problems,
    digit_id,
)
from contracts.export import (
    EXPORT_COLUMNS,
    EXPORT_SPEC,
    RECRUITMENT_COLUMNS,
    RECRUITMENT_SCHEMA_FILE,
    RECRUITMENT_SPEC,
    TRIALS_COLUMNS,
    TRIALS_SCHEMA_FILE,
    TRIALS_SPEC,
    ExportColumn,
    export_row_problems,
    row_problems,
)
from contracts.manifest import (
    DONOR_CONDITION,
    MANIFEST_NAME,
    SCHEMA_VERSION,
    check_manifest,
    manifest_problems,
)
from contracts.validation import ContractError

__all__ = [
    "CHECKS_NAME",
    "CHECKS_SCHEMA_VERSION",
    "DONOR_CONDITION",
    "EXPORT_COLUMNS",
    "EXPORT_SPEC",
    "MANIFEST_NAME",
    "RECRUITMENT_COLUMNS",
    "RECRUITMENT_SCHEMA_FILE",
    "RECRUITMENT_SPEC",
    "SCHEMA_VERSION",
    "TRIALS_COLUMNS",
    "TRIALS_SCHEMA_FILE",
    "TRIALS_SPEC",
    "ContractError",
    "ExportColumn",
    "check_checks",
    "check_manifest",
    "checks_problems",
    "digit_id",
    "export_row_problems",
    "manifest_problems",
    "row_problems",
]
