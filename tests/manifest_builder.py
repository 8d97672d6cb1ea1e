"""Well-formed stimulus manifests as plain dicts, no files (the contract reads none): version 2 with any
conditions and either kind of stimulus, and the same set written as version 1. Shared by the contract tests
(tests/test_contracts.py and others); a test breaks one rule in a copy and expects the message naming it.
"""

from __future__ import annotations

from typing import Any

FPS = 30.0
SR = 16000
PAPER_CONDITIONS = (("original", "natural"), ("predicted", "system"), ("mismatched", "mismatched"))
VIDEO_FIELDS = {"container": "webm", "video_codec": "vp9", "audio_codec": "opus", "width": 320, "height": 240}
ORIGINS = {"natural": {"type": "recording"}, "mismatched": {"type": "recording"}, "system": {"type": "files"}}


def _hex(i: int) -> str:
    return f"{i:064x}"


def v2_manifest(
    n_utterances: int = 4,
    conditions: tuple[tuple[str, str], ...] = PAPER_CONDITIONS,
    *,
    kind: str = "motion",
    study_id: str = "built",
) -> dict[str, Any]:
    """A version-2 manifest of n_utterances x conditions ((name, role) pairs), every stimulus of `kind`:
    utterance u lasts (60 + 3 u) / 30 s, a motion has that many frames plus one, a video that many."""
    utterances, stimuli = [], []
    for u in range(n_utterances):
        name = f"utt_{u:04d}"
        n_intervals = 60 + 3 * u
        duration_s = n_intervals / FPS
        utterances.append({
            "utterance": name,
            "duration_s": duration_s,
            "audio": {"path": f"audio/{name}.wav", "sha256": _hex(u), "sr": SR,
                      "n_samples": round(duration_s * SR)},
        })  # fmt: skip
        for c, (condition, role) in enumerate(conditions):
            stim = {
                "id": f"{name}/{condition}", "utterance": name, "condition": condition, "kind": kind,
                "path": f"motion/{name}/{condition}.bvh", "sha256": _hex(1000 + 100 * u + c),
                "duration_s": duration_s, "fps": FPS, "n_frames": n_intervals + 1,
                "donor": f"utt_{(u + 1) % n_utterances:04d}" if role == "mismatched" else None,
            }  # fmt: skip
            if kind == "video":
                stim |= {"path": f"video/{name}/{condition}.webm", "n_frames": n_intervals, **VIDEO_FIELDS}
            stimuli.append(stim)
    return {
        "schema_version": 2,
        "study_id": study_id,
        "created_utc": "2026-12-13T13:00:00Z",
        "generator": {
            "version": "0.1.0",
            "checkpoint_sha256": "0" * 64,
            "config": {"built": True},
            "postprocess": "paper",
            "seed": 0,
            "stimuli": {
                "study_id": study_id,
                "n_utterances": n_utterances,
                "fps": FPS,
                "target_dbfs": -20.0,
                "audio_level_dbfs": -20.0,
            },
        },  # fmt: skip
        "fps": FPS,
        "conditions": [{"name": n, "role": r, "origin": dict(ORIGINS[r])} for n, r in conditions],
        "utterances": utterances,
        "stimuli": stimuli,
    }


def v1_manifest(n_utterances: int = 4) -> dict[str, Any]:
    """The paper's set as version 1 wrote it: conditions a list of names, no kind."""
    m = v2_manifest(n_utterances)
    m["schema_version"] = 1
    m["conditions"] = [c["name"] for c in m["conditions"]]
    for stim in m["stimuli"]:
        del stim["kind"]
    return m
