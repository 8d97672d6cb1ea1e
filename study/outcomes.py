"""What a participant is given at the end page: the completion code and redirect for a completed
participation, the screened-out code and redirect for one that a check ended early; never the completion code
to a screened-out or excluded participant. Deployment configuration (STUDY_COMPLETION_CODE,
STUDY_COMPLETION_URL, STUDY_SCREENED_OUT_CODE, STUDY_SCREENED_OUT_URL; docs/deploy.md), never the repository:
read by create_app.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from urllib.parse import quote

from study.models import Participant

OUTCOME_KEYS = ("COMPLETION_CODE", "COMPLETION_URL", "SCREENED_OUT_CODE", "SCREENED_OUT_URL")
MAX_CODE_LENGTH = 100


@dataclass(frozen=True)
class Outcome:
    """The end page's code and redirect (either may be None: then the page shows no code / no redirect)."""

    kind: str  # "completed" or "screened_out"
    code: str | None
    redirect_url: str | None


def outcome_config_problems(config: Mapping[str, object]) -> list[str]:
    """What is wrong with the four settings, one line each naming the environment variable."""
    problems = []
    for kind in ("COMPLETION", "SCREENED_OUT"):
        code, url = config.get(f"{kind}_CODE"), config.get(f"{kind}_URL")
        if code is not None and (not isinstance(code, str) or not 1 <= len(code) <= MAX_CODE_LENGTH):
            problems.append(f"STUDY_{kind}_CODE: must be 1..{MAX_CODE_LENGTH} characters, got {code!r}")
        if url is not None and (not isinstance(url, str) or not url.startswith("https://")):
            problems.append(f"STUDY_{kind}_URL: must be an https:// URL, got {url!r}")
    if config.get("COMPLETION_CODE") and config.get("COMPLETION_CODE") == config.get("SCREENED_OUT_CODE"):
        problems.append("STUDY_SCREENED_OUT_CODE: must differ from STUDY_COMPLETION_CODE")
    return problems


def outcome_for(participant: Participant, config: Mapping[str, object]) -> Outcome | None:
    """The end page's outcome for a participant who reached it (completed or screened out), else None."""
    if participant.status not in ("completed", "screened_out"):
        return None
    # an excluded participant gets the screened-out code whatever the status says
    kind = "screened_out" if participant.excluded else participant.status
    key = {"completed": "COMPLETION", "screened_out": "SCREENED_OUT"}[kind]
    code, url = config.get(f"{key}_CODE") or None, config.get(f"{key}_URL") or None
    if url is not None and code is not None:
        url = str(url).replace("{code}", quote(str(code), safe=""))
    return Outcome(kind=kind, code=code, redirect_url=url)
