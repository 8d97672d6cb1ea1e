"""The file contracts between generator, study and analysis: the stimulus manifest (docs/manifest.md,
manifest.schema.json) and the ratings export (docs/export.md, export.schema.json). Standard library and
jsonschema only, so every package can import it without torch, librosa, flask or pandas.
"""

from __future__ import annotations

from contracts.export import EXPORT_COLUMNS, EXPORT_SPEC, ExportColumn, export_row_problems
from contracts.manifest import (
    DONOR_CONDITION,
    MANIFEST_NAME,
    SCHEMA_VERSION,
    check_manifest,
    manifest_problems,
)
from contracts.validation import ContractError

__all__ = [
    "DONOR_CONDITION",
    "EXPORT_COLUMNS",
    "EXPORT_SPEC",
    "MANIFEST_NAME",
    "SCHEMA_VERSION",
    "ContractError",
    "ExportColumn",
    "check_manifest",
    "export_row_problems",
    "manifest_problems",
]
